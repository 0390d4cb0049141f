"""`patrol experiments run|list`: configs expanded into sweep units, run end to end on the
synthetic city, finished after a kill, and the same on Ray.

The end-to-end runs are tiny: one algorithm × 1 seed × 1 training shift on empty roads,
evaluated on 2 held-out shifts, no heuristics: two units, each a `patrol agents` subprocess.
"""

from __future__ import annotations

import csv
import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from study_kit import fake_city_dirs

from experiments import study_config
from experiments.cli import main
from experiments.study_files import CURVE_COLUMNS, EPISODE_KEYS, read_summary

PATROL = [sys.executable, "-m", "experiments.cli"]
TINY = """
title: tiny
analysis: compare
algos: [ddqn]
heuristics: []
compare: []
budgets:
  quick:
    seeds: 1
    shifts: 1
    episodes: 2
    cities:
      synthetic: {train: none, eval: none}
"""


def test_real_city_budgets_replay_the_ingested_incidents_and_refuse_without_them(
    tmp_path: Path,
) -> None:
    cfg = study_config.load("baselines")
    with pytest.raises(study_config.StudyConfigError, match=r"make ingest CITY=.*incidents"):
        study_config.expand(cfg, "medium", runs_dir=tmp_path,
                            scenario_dirs={c.scenario: tmp_path for c in cfg.budget("medium").cities})  # fmt: skip
    exp = study_config.expand(cfg, "medium", runs_dir=tmp_path,
                              scenario_dirs=fake_city_dirs(cfg, "medium", tmp_path))  # fmt: skip
    files = {s.city.scenario: s.settings.incidents_file for s in exp.sweeps}
    assert files == {
        "seattle-downtown": str(tmp_path / "data/seattle/incidents.parquet"),
        "dc-downtown": str(tmp_path / "data/dc/incidents.parquet"),
    }
    assert all(s.key.endswith("-real-incidents") for s in exp.sweeps)
    paper = study_config.expand(cfg, "paper", runs_dir=tmp_path,
                                scenario_dirs=fake_city_dirs(cfg, "paper", tmp_path))  # fmt: skip
    assert paper.sweeps[1].settings.incidents_file == str(tmp_path / "data/dc/incidents.parquet")
    quick = study_config.expand(cfg, "quick", runs_dir=tmp_path,
                                scenario_dirs=fake_city_dirs(cfg, "quick", tmp_path))  # fmt: skip
    assert [s.settings.incidents_file for s in quick.sweeps] == [None]


def test_a_budgets_notes_are_reported_at_that_budget_only() -> None:
    """What a budget says of its cities (DC in replay) is not printed on another's report."""
    cfg = study_config.load("dqn-vs-ddqn")
    assert not any("dc-downtown" in n for n in cfg.notes_for("quick"))
    assert any("dc-downtown is evaluated in replay" in n for n in cfg.notes_for("paper"))
    assert any("both cities are trained and evaluated in replay" in n
               for n in cfg.notes_for("medium"))  # fmt: skip
    assert cfg.notes_for("quick") == cfg.notes


@pytest.mark.parametrize("name", study_config.config_names())
def test_every_shipped_config_expands_into_its_units(name: str, tmp_path: Path) -> None:
    from experiments import sweep

    cfg = study_config.load(name)
    assert set(cfg.budgets) >= {"quick", "paper"}
    for budget, b in cfg.budgets.items():
        exp = study_config.expand(cfg, budget, runs_dir=tmp_path,
                                  scenario_dirs=fake_city_dirs(cfg, budget, tmp_path))  # fmt: skip
        assert [s.city for s in exp.sweeps] == list(b.cities)
        for s in exp.sweeps:
            assert s.settings.seeds == list(range(b.seeds)) and s.settings.shifts == b.shifts
            assert f"env.traffic={s.city.train_traffic}" in s.settings.sets
            assert s.settings.traffic == s.city.eval_traffic
            assert s.settings.out is not None and s.settings.out.parts[-3:-1] == (
                "_sweeps",
                s.city.scenario,
            )
            units = sweep.units(s.settings.out, scenario=s.settings.scenario,
                                cpus=dict.fromkeys(cfg.algos, 1), seeds=s.settings.seeds,
                                sets=s.settings.sets, shifts=b.shifts,
                                heuristics=s.settings.heuristics, episodes=b.episodes, seed=0,
                                prefix=f"{s.key}/")  # fmt: skip
            trains = [u for u in units if u.is_train]
            assert len(trains) == len(cfg.algos) * b.seeds
            # + the heuristics' evaluation, and oracle-plan's where it is one of them
            assert len(units) == 2 * len(trains) + 1 + ("oracle-plan" in cfg.heuristics)
            variants = study_config.variant_units(units, cfg.variants, s.settings.out, "")
            assert len(variants) == 2 * len(cfg.variants) * len(trains)
            if cfg.analysis == "noise":
                levels = cfg.noise_levels(budget)
                noisy = study_config.noise_units(units, levels, s.settings.out, "")
                assert len(noisy) == (len(levels) - 1) * (len(units) - len(trains))
                assert all(u.argv[-2] == "--noise" for u in noisy)
    if cfg.analysis == "compare":
        named = {*cfg.algos, *cfg.heuristics}
        named |= {n for a in cfg.algos for v in cfg.variants for n in v.policies(a)}
        assert cfg.compare and all(a in named and b in named for a, b in cfg.compare)


def test_the_paper_budget_shares_trained_runs_between_experiments(tmp_path: Path) -> None:
    """The same city and budget: the same sweep folder, so a run is trained once."""
    outs = {}
    for name in ("dqn-vs-ddqn", "ddqn-vs-ppo", "cross-city", "noise", "baselines"):
        cfg = study_config.load(name)
        exp = study_config.expand(cfg, "paper", runs_dir=tmp_path,
                                  scenario_dirs=fake_city_dirs(cfg, "paper", tmp_path))  # fmt: skip
        outs[name] = {s.city.scenario: s.settings.out for s in exp.sweeps}
    assert len({json.dumps({k: str(v) for k, v in o.items()}) for o in outs.values()}) == 1
    assert set(outs["noise"]) == {"seattle-downtown", "dc-downtown"}


def test_a_configs_own_settings_keep_its_runs_apart_from_the_defaults(tmp_path: Path) -> None:
    """transfer-targets trains in the `targets` action space: never in cross-city's folders."""
    outs = {}
    for name in ("cross-city", "transfer-targets"):
        cfg = study_config.load(name)
        exp = study_config.expand(cfg, "paper", runs_dir=tmp_path,
                                  scenario_dirs=fake_city_dirs(cfg, "paper", tmp_path))  # fmt: skip
        outs[name] = {s.city.scenario: s.settings.out for s in exp.sweeps}
        assert all("env.action_space=targets" in s.settings.sets
                   for s in exp.sweeps) == (name == "transfer-targets")  # fmt: skip
    dc = outs["cross-city"]["dc-downtown"], outs["transfer-targets"]["dc-downtown"]
    assert dc[1].name == f"{dc[0].name}-action_space-targets"


def test_cross_city_evaluates_each_citys_runs_on_the_others_shifts(tmp_path: Path) -> None:
    from experiments import sweep

    cfg = study_config.load("cross-city")
    exp = study_config.expand(cfg, "paper", runs_dir=tmp_path,
                              scenario_dirs=fake_city_dirs(cfg, "paper", tmp_path))  # fmt: skip
    built = {s.city.scenario: sweep.units(
        s.settings.out, scenario=s.settings.scenario, cpus=dict.fromkeys(cfg.algos, 1),
        seeds=s.settings.seeds, sets=s.settings.sets, shifts=100, heuristics=[], episodes=20,
        seed=0, prefix=f"{s.key}/") for s in exp.sweeps}  # fmt: skip
    moved = study_config.transfer_units(built["dc-downtown"], built["seattle-downtown"],
                                        tmp_path / "sea", "sea/", "dc-downtown")  # fmt: skip
    assert len(moved) == len(cfg.algos) * 10
    u = next(m for m in moved if m.folder.name == "ppo-seed3")
    source = next(t for t in built["dc-downtown"] if t.name == u.needs)
    assert source.is_train and source.folder.name == "ppo-seed3"
    argv = list(u.argv)
    assert argv[argv.index("--policy") + 1] == f"ppo-seed3={source.folder}"
    assert "seattle-downtown" in argv[argv.index("--scenario") + 1]  # the target's set
    assert (
        argv[argv.index("--out") + 1] == str(u.folder) and u.policy == source.folder / "policy.pt"
    )


def test_a_malformed_config_is_refused_by_name(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(TINY.replace("algos: [ddqn]", "algos: [ddqn, sarsa]"))
    with pytest.raises(study_config.StudyConfigError, match=r"bad.yaml: algos \['ddqn', 'sarsa'\]"):
        study_config.load(bad)
    bad.write_text(TINY.replace("heuristics: []", "heuristics: [oracle-plan, patrol-car]"))
    with pytest.raises(study_config.StudyConfigError, match=r"heuristics \['oracle-plan', 'patr"):
        study_config.load(bad)
    bad.write_text(TINY.replace("heuristics: []", "heuristics: [oracle-plan, risk-tour]"))
    assert study_config.load(bad).heuristics == ("oracle-plan", "risk-tour")  # the yardstick
    bad.write_text(TINY.replace("eval: none", "eval: fast"))
    with pytest.raises(study_config.StudyConfigError, match="city synthetic: traffic of"):
        study_config.load(bad)
    with pytest.raises(study_config.StudyConfigError, match="no experiment config 'nope'"):
        study_config.load("nope")
    with pytest.raises(study_config.StudyConfigError, match="no budget 'huge'"):
        study_config.load("noise").budget("huge")


def _run(config: Path, runs: Path, build: Path, *extra: str) -> list[str]:
    return ["experiments", "run", str(config), "--runs-dir", str(runs), "--build-dir", str(build),
            *extra]  # fmt: skip


def _ran(stdout: str) -> set[str]:
    return {
        ln.split()[1].split("/", 2)[-1] for ln in stdout.splitlines() if ln.startswith("  ran ")
    }


@pytest.fixture(scope="module")
def tiny(synthetic_build: Path, tmp_path_factory: pytest.TempPathFactory):
    root = tmp_path_factory.mktemp("study")
    config = root / "tiny.yaml"
    config.write_text(TINY)
    runs, build = root / "runs", synthetic_build.parent.parent
    res = subprocess.run([*PATROL, *_run(config, runs, build, "--jobs", "2")],
                         capture_output=True, text=True, timeout=900)  # fmt: skip
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    return config, runs, build, res.stdout


def test_an_experiment_writes_its_folder(tiny) -> None:
    config, runs, build, stdout = tiny
    folder = runs / "experiments" / "tiny"
    s = read_summary(folder)
    assert (s.experiment, s.budget, s.seeds, s.scenarios) == ("tiny", "quick", [0], ["synthetic"])
    assert s.tables == ["table.md"]
    assert s.traffic == {"synthetic": "train none, evaluate none"}
    assert s.dates["synthetic"]["held_out"] == ["2024-10-22", "2024-10-28"]
    assert set(s.dates["synthetic"]["eval"]) <= {f"2024-10-{d}" for d in range(22, 29)}
    assert s.command.startswith("patrol experiments run")
    assert f"--build-dir {build}" in s.command  # the folder it read the city from
    with (folder / "curves.csv").open() as fh:
        curves = list(csv.DictReader(fh))
    assert list(curves[0]) == CURVE_COLUMNS
    assert [(r["policy"], r["algo"], r["seed"], r["shift"]) for r in curves] == [
        ("ddqn-seed0", "ddqn", "0", "0")]  # fmt: skip
    (log,) = (runs / "experiments/_sweeps").glob("synthetic/*/train/ddqn-seed0/episodes.csv")
    with log.open() as fh:  # the training run's own log of its shifts
        assert float(curves[0]["reward"]) == float(next(csv.DictReader(fh))["reward"])
    with (folder / "episodes.csv").open() as fh:
        episodes = list(csv.DictReader(fh))
    assert list(episodes[0])[: len(EPISODE_KEYS)] == EPISODE_KEYS
    assert sorted((r["run_seed"], r["episode"]) for r in episodes) == [("0", "0"), ("0", "1")]
    assert {(r["trained_on"], r["scenario"], r["traffic"], r["noise"], r["algo"])
            for r in episodes} == {("synthetic", "synthetic", "none", "1.0", "ddqn")}  # fmt: skip
    table = (folder / "table.csv").read_text().splitlines()
    assert table[0].startswith("scenario,trained_on,noise,policy,seeds,episodes,reward,reward_ci95")
    assert table[1].startswith("synthetic,synthetic,1.0,ddqn,1,2,")
    mean = sum(float(r["reward"]) for r in episodes) / 2
    assert float(table[1].split(",")[6]) == pytest.approx(mean, rel=1e-12)
    assert "## synthetic" in (folder / "table.md").read_text()
    assert json.loads((folder / "run.json").read_text())["inputs_sha256"]
    assert "sweep: 2 units: 2 ran, 0 skipped, 0 failed" in stdout


def test_an_experiment_draws_its_figures_and_maps_from_a_replayed_shift(tiny) -> None:
    """The summary lists figures and maps that are in the folder; the map's shift is episode 0
    of the evaluation replayed with the learner and the risk tour (the same incidents)."""
    _, runs, _, _ = tiny
    folder = runs / "experiments" / "tiny"
    s = read_summary(folder)
    assert [f.path for f in s.figures] == [
        "figures/learning_curves.png", "figures/zone_hours.png",
        "figures/patrol_map_synthetic.png"]  # fmt: skip
    for f in s.figures:
        assert (folder / f.path).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", f.path
    assert [m.path for m in s.maps] == ["maps/map_synthetic.html"]
    assert "plotly" in (folder / s.maps[0].path).read_text()
    assert "ddqn patrol" in s.maps[0].caption
    with (folder / "episodes.csv").open() as fh:
        (evaluated,) = [r for r in csv.DictReader(fh) if r["episode"] == "0"]
    with (folder / "paths.csv").open() as fh:
        paths = list(csv.DictReader(fh))
    assert {(r["policy"], r["run_seed"], r["date"]) for r in paths} == {
        ("ddqn", "0", evaluated["date"]), ("risk-tour", "0", evaluated["date"])}  # fmt: skip
    with (folder / "incidents.csv").open() as fh:
        incidents = list(csv.DictReader(fh))
    for policy in ("ddqn", "risk-tour"):
        assert sum(r["policy"] == policy for r in incidents) == int(evaluated["incidents"])
    caught = sum(r["policy"] == "ddqn" and r["intercepted"] == "True" for r in incidents)
    assert caught == int(evaluated["intercepted"])  # the evaluated episode, replayed
    with (folder / "zone_hours.csv").open() as fh:
        hours = {(r["zone_id"], r["hour"]) for r in csv.DictReader(fh)}
    assert len(hours) == 24 * len({z for z, _ in hours})
    assert any(n.startswith("maps: synthetic, episode 0 ") for n in s.notes), s.notes


def test_a_learner_of_another_action_space_is_replayed_in_its_own(synthetic_build: Path,
                                                                   tmp_path: Path) -> None:  # fmt: skip
    """A config's `set:` trains in `targets` (transfer-targets does): the map's shift replays
    the learner in `targets` and the risk tour beside it in `slots`, each its own env."""
    config = tmp_path / "targets.yaml"
    config.write_text(
        TINY.replace("compare: []\n", "compare: []\nset: [env.action_space=targets]\n")
    )
    runs = tmp_path / "runs"
    res = subprocess.run([*PATROL, *_run(config, runs, synthetic_build.parent.parent)],
                         capture_output=True, text=True, timeout=900)  # fmt: skip
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    with (runs / "experiments" / "targets" / "paths.csv").open() as fh:
        paths = list(csv.DictReader(fh))
    assert {r["policy"] for r in paths} == {"ddqn", "risk-tour"}
    (train,) = (runs / "experiments" / "_sweeps" / "synthetic").glob("*-action_space-targets/train")
    assert json.loads((train / "ddqn-seed0" / "run.json").read_text())["action_space"] == "targets"


def test_a_rerun_that_runs_no_unit_keeps_the_recorded_shifts(tiny, tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    config, done, build, _ = tiny
    runs = tmp_path / "runs"
    shutil.copytree(done, runs)  # copy2: the checkpoints stay older than their evaluations
    folder = runs / "experiments" / "tiny"
    recorded = (folder / "paths.csv").stat().st_mtime_ns
    assert main(_run(config, runs, build)) == 0
    assert "sweep: 2 units: 0 ran, 2 skipped, 0 failed" in capsys.readouterr().out
    assert (folder / "paths.csv").stat().st_mtime_ns == recorded
    s = read_summary(folder)
    assert "maps: the recorded shifts are kept (no unit ran since they were recorded)" in s.notes
    assert [f.path for f in s.figures] == [
        f.path for f in read_summary(done / "experiments/tiny").figures
    ]


@pytest.mark.slow
def test_a_killed_run_rerun_finishes_the_rest_and_gives_the_same_table(
    tiny, tmp_path: Path
) -> None:
    """SIGTERM once the training run has finished, in its evaluation; the rerun skips the
    training run, evaluates it and ends with the table of the uninterrupted run."""
    config, done, build, _ = tiny
    runs = tmp_path / "runs"
    with subprocess.Popen([*PATROL, *_run(config, runs, build, "--jobs", "1")],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) as proc:  # fmt: skip
        assert proc.stdout is not None
        first = []
        for line in proc.stdout:
            first.append(line)
            if " finished " in line and "/train/ddqn-seed0" in line:
                time.sleep(3)  # into the evaluation
                proc.send_signal(signal.SIGTERM)
                break
        proc.wait(timeout=120)
    assert proc.returncode != 0, "".join(first)
    assert not (runs / "experiments" / "tiny" / "summary.json").exists()
    res = subprocess.run([*PATROL, *_run(config, runs, build)], capture_output=True, text=True,
                         timeout=900)  # fmt: skip
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert _ran(res.stdout) == {"eval/ddqn-seed0"}
    assert "sweep: 2 units: 1 ran, 1 skipped, 0 failed" in res.stdout
    name = "experiments/tiny/table.csv"
    assert (runs / name).read_text() == (done / name).read_text()


def test_noise_trains_the_learners_again_at_a_level_and_pairs_them_with_the_clean_ones(
    tiny, tmp_path: Path
) -> None:
    """train_noise: DDQN trained again with every channel's noise × 8 and evaluated at × 8 on
    the sweep's shifts, beside the clean-trained DDQN there (the tiny sweep's, not trained
    again); a level the experiment does not evaluate is refused."""
    import yaml

    _, runs, build, _ = tiny
    config = tmp_path / "tiny-noise.yaml"
    config.write_text(TINY.replace("analysis: compare", "analysis: noise\nnoise: [1, 8]")
                      .replace("    episodes: 2\n", "    episodes: 2\n    train_noise: [8]\n"))  # fmt: skip
    res = subprocess.run([*PATROL, *_run(config, runs, build)], capture_output=True, text=True,
                         timeout=900)  # fmt: skip
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert _ran(res.stdout) == {"noise-8/ddqn-seed0", "noise-trained/train/ddqn-noise8-seed0",
                                "noise-trained/eval/ddqn-noise8-seed0"}  # fmt: skip
    (run,) = (runs / "experiments/_sweeps").glob(
        "synthetic/*/noise-trained/train/ddqn-noise8-seed0"
    )
    from agents.collect import env_settings
    from agents.config import config_from_dict

    trained = config_from_dict(yaml.safe_load((run / "config.yaml").read_text()))
    assert trained.env.telemetry_noise == 8.0
    telemetry = env_settings(trained, dates=["2024-10-01"])["telemetry"]  # what its envs get
    assert (telemetry.gnss_noise, telemetry.speed_noise) == pytest.approx((8 * 0.02, 8 * 0.3))
    folder = runs / "experiments" / "tiny-noise"
    with (folder / "episodes.csv").open() as fh:
        seen = {(r["algo"], r["noise"]) for r in csv.DictReader(fh)}
    assert seen == {("ddqn", "1.0"), ("ddqn", "8.0"), ("ddqn-noise8", "8.0")}
    md = (folder / "table.md").read_text()
    assert "## Trained at the noise level it is evaluated at" in md
    assert "| synthetic | ddqn | × 8 | " in md
    config.write_text(config.read_text().replace("train_noise: [8]", "train_noise: [4]"))
    with pytest.raises(study_config.StudyConfigError, match="train_noise is for a noise"):
        study_config.load(config)


def test_variants_retrain_each_learner_with_their_overrides_beside_the_configs_own(
    tiny, tmp_path: Path
) -> None:
    """agents-ablations' variants: DDQN trained again in `drive` and warm-started in
    `targets` on the decision's scale (its imitation checkpoint evaluated too, in an env of
    that scale: the checkpoints' layout says which), each on the sweep's shifts beside the
    tiny sweep's own DDQN (not trained again), paired with it in the table; a bad override
    is refused, naming its variant, before any unit runs."""
    from experiments import study

    _, runs, build, _ = tiny
    config = tmp_path / "tiny-variants.yaml"
    config.write_text(TINY.replace("compare: []", """compare: ["ddqn_drive:ddqn", "ddqn_warm:ddqn_warm_imitation"]
variants:
  drive: [env.action_space=drive]
  warm: [env.action_space=targets, env.target_scale=decision, warm_start.source=risk-tour, warm_start.shifts=1, warm_start.pretrain_steps=20]"""))  # fmt: skip
    res = subprocess.run([*PATROL, *_run(config, runs, build, "--jobs", "2")],
                         capture_output=True, text=True, timeout=900)  # fmt: skip
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert _ran(res.stdout) == {f"variants/{k}/ddqn_{v}-seed0" for k in ("train", "eval")
                                for v in ("drive", "warm")}  # fmt: skip
    (sweep_dir,) = (runs / "experiments/_sweeps/synthetic").glob("*/variants")
    trained = {v: json.loads((sweep_dir / f"train/ddqn_{v}-seed0/run.json").read_text())
               for v in ("drive", "warm")}  # fmt: skip
    assert {v: r["action_space"] for v, r in trained.items()} == {"drive": "drive",
                                                                  "warm": "targets"}  # fmt: skip
    import yaml  # the warm run trained on the decision's scale, and was evaluated (above) in it

    warm = yaml.safe_load((sweep_dir / "train/ddqn_warm-seed0/config.yaml").read_text())
    assert warm["env"]["target_scale"] == "decision"
    folder = runs / "experiments" / "tiny-variants"
    with (folder / "episodes.csv").open() as fh:
        seen = {r["algo"] for r in csv.DictReader(fh)}
    assert seen == {"ddqn", "ddqn_drive", "ddqn_warm", "ddqn_warm_imitation"}
    with (folder / "curves.csv").open() as fh:
        assert {r["algo"] for r in csv.DictReader(fh)} == {"ddqn", "ddqn_drive", "ddqn_warm"}
    md = (folder / "table.md").read_text()
    assert "| synthetic | ddqn_drive − ddqn | 2 | " in md
    assert "| synthetic | ddqn_warm − ddqn_warm_imitation | 2 | " in md
    assert "risk covered / shift: difference [95 % CI] (p)" in md
    config.write_text(config.read_text().replace("action_space=drive", "action_space=jump"))
    with pytest.raises(study_config.StudyConfigError, match="variant 'drive' \\(ddqn\\): .*jump"):
        study.plan(study_config.load(config), "quick", runs_dir=runs, build_dir=str(build))


def test_a_partial_run_writes_the_tables_of_the_finished_units_and_runs_nothing(
    tiny, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--partial, halfway through an experiment of several sessions: the tiny sweep's DDQN is
    finished, its variant `later` is not (the variants test trains others into the same
    sweep); the table shows DDQN, says the variant's pair has no rows yet, and the summary
    says how much is done and which command finishes it."""
    config, done, build, _ = tiny
    runs = tmp_path / "runs"
    shutil.copytree(done, runs)
    config = tmp_path / "halfway.yaml"
    config.write_text(TINY.replace("compare: []", 'compare: ["ddqn_later:ddqn"]\nvariants:\n'
                                   "  later: [env.action_space=drive]"))  # fmt: skip
    assert main(_run(config, runs, build, "--partial")) == 0
    out = capsys.readouterr().out
    assert "partial: 2 of 4 units finished" in out and "started" not in out
    assert not list((runs / "experiments/_sweeps").glob("synthetic/*/variants/*/ddqn_later-*"))
    folder = runs / "experiments" / "halfway"
    md = (folder / "table.md").read_text()
    assert "\n| ddqn | 1 | 2 | " in md and "\n| ddqn_later |" not in md
    assert "| synthetic | ddqn_later − ddqn | 0 | no rows of ddqn_later yet |" in md
    (note,) = [n for n in read_summary(folder).notes if n.startswith("partial: ")]
    assert f"`patrol experiments run {config} --budget quick" in note


def test_a_variant_needs_a_compare_experiment_and_a_pair_names_known_policies(
    tmp_path: Path,
) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(TINY.replace("analysis: compare", "analysis: noise\nnoise: [1, 2]")
                   + "variants:\n  drive: [env.action_space=drive]\n")  # fmt: skip
    with pytest.raises(study_config.StudyConfigError, match="variants are a compare"):
        study_config.load(bad)
    bad.write_text(TINY + "variants:\n  Drive: [env.action_space=drive]\n")
    with pytest.raises(study_config.StudyConfigError, match="variant 'Drive': a name of a-z"):
        study_config.load(bad)
    bad.write_text(TINY.replace("compare: []", 'compare: ["ddqn_drive:ddqn"]'))
    with pytest.raises(study_config.StudyConfigError, match="compare ddqn_drive:ddqn: "):
        study_config.load(bad)


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:Precision loss occurred:RuntimeWarning")  # 2 episodes
def test_the_ray_backend_gives_the_local_backends_results(tiny, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    ray = pytest.importorskip("ray")
    config, done, build, _ = tiny
    runs = tmp_path / "runs"
    sigterm = signal.getsignal(signal.SIGTERM)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        assert main(_run(config, runs, build, "--ray")) == 0
    finally:
        ray.shutdown()
        signal.signal(signal.SIGTERM, sigterm)
    out = capsys.readouterr().out
    assert "sweep: 2 units: 2 ran, 0 skipped, 0 failed" in out and "queued " in out
    for name in ("table.csv", "curves.csv"):
        path = f"experiments/tiny/{name}"
        assert (runs / path).read_text() == (done / path).read_text(), name


@pytest.mark.slow
def test_dqn_vs_ddqn_runs_end_to_end_at_the_quick_budget(
    synthetic_build: Path, tmp_path: Path
) -> None:
    """The shipped config, as `make dqn-vs-ddqn BUDGET=quick` runs it."""
    runs = tmp_path / "runs"
    res = subprocess.run([*PATROL, "experiments", "run", "dqn-vs-ddqn", "--budget", "quick",
                          "--jobs", "2", "--runs-dir", str(runs),
                          "--build-dir", str(synthetic_build.parent.parent)],
                         capture_output=True, text=True, timeout=1800)  # fmt: skip
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    folder = runs / "experiments" / "dqn-vs-ddqn"
    s = read_summary(folder)
    assert [c.verdict for c in s.claims] == ["not comparable"]  # quick: not the study's budget
    assert s.claims[0].measured.startswith("synthetic: t(1) = ")
    table = (folder / "table.md").read_text()
    assert "| synthetic | ddqn − dqn | 2 |" in table
    policies = {ln.split(",")[3] for ln in (folder / "table.csv").read_text().splitlines()[1:]}
    assert policies == {"dqn", "ddqn", "risk-tour", "idleness", "greedy", "fixed-loop", "random"}
    with (folder / "curves.csv").open() as fh:
        assert {r["algo"] for r in csv.DictReader(fh)} == {"dqn", "ddqn"}


# the tiny config on two cities, with the random heuristic that retention needs
TWO_CITIES = (
    TINY.replace("analysis: compare", "analysis: cross-city")
    .replace("heuristics: []", "heuristics: [random]")
    .replace("compare: []\n", "")
    + "      synthetic-b: {train: none, eval: none}\n"
)


@pytest.mark.slow
def test_cross_city_evaluates_a_checkpoint_on_another_city(synthetic_build: Path,
                                                           tmp_path: Path) -> None:  # fmt: skip
    """Two cities (the synthetic recipe built with another seed is another street grid and
    other traffic): each city's run drives the other's saved shifts with no retraining."""
    import shutil

    from sumo_nets.recipes import build_scenario

    build = tmp_path / "build"
    shutil.copytree(synthetic_build, build / "scenarios" / "synthetic")
    other = build_scenario("synthetic", build=tmp_path / "b", seed=1).parent
    shutil.move(other, build / "scenarios" / "synthetic-b")
    yaml_path = build / "scenarios" / "synthetic-b" / "scenario.yaml"
    yaml_path.write_text(yaml_path.read_text().replace("name: synthetic\n", "name: synthetic-b\n"))
    config = tmp_path / "two.yaml"
    config.write_text(TWO_CITIES)
    runs = tmp_path / "runs"
    res = subprocess.run([*PATROL, *_run(config, runs, build, "--jobs", "2")],
                         capture_output=True, text=True, timeout=1800)  # fmt: skip
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "sweep: 8 units: 8 ran" in res.stdout  # 2 × (train, eval, random) + 2 transfers
    folder = runs / "experiments" / "two"
    with (folder / "episodes.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    moved = {(r["trained_on"], r["scenario"]) for r in rows if r["algo"] == "ddqn"}
    assert moved == {("synthetic", "synthetic"), ("synthetic-b", "synthetic-b"),
                     ("synthetic", "synthetic-b"), ("synthetic-b", "synthetic")}  # fmt: skip
    table = (folder / "table.md").read_text()
    assert "| synthetic → synthetic-b | ddqn |" in table
    assert "| synthetic-b → synthetic | ddqn |" in table
    assert "## synthetic-b, trained on synthetic" in table
