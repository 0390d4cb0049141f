"""`patrol agents sweep`: the whole table in one command, resumed unit by unit, and on Ray.

Real runs, tiny: one algorithm × 2 seeds × 1 shift on empty roads, two heuristics, two
evaluation episodes — five units, each a `patrol agents train|evaluate` subprocess.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from experiments.cli import main
from experiments.sweep import Unit

PATROL = [sys.executable, "-m", "experiments.cli"]
OUTPUTS = {
    "train/ddqn-seed0": "train/ddqn-seed0/policy.pt",
    "train/ddqn-seed1": "train/ddqn-seed1/policy.pt",
    "eval/ddqn-seed0": "eval/ddqn-seed0/metrics.json",
    "eval/ddqn-seed1": "eval/ddqn-seed1/metrics.json",
    "eval/heuristics": "eval/heuristics/metrics.json",
}


def _args(scenario: Path, out: Path, *extra: str) -> list[str]:
    return ["agents", "sweep", "--scenario", str(scenario), "--algo", "ddqn", "--seeds", "2",
            "--shifts", "1", "--set", "env.traffic=none", "logger.progress=false",
            "--heuristics", "idleness", "random", "--episodes", "2", "--traffic", "none",
            "--out", str(out), *extra]  # fmt: skip


def _sweep(scenario: Path, out: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    res = subprocess.run([*PATROL, *_args(scenario, out, *extra)], capture_output=True,
                         text=True, timeout=600)  # fmt: skip
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    return res


def _ran(stdout: str) -> set[str]:
    return {ln.split()[1] for ln in stdout.splitlines() if ln.startswith("  ran ")}


def _mtimes(out: Path) -> dict[str, int]:
    return {unit: (out / f).stat().st_mtime_ns for unit, f in OUTPUTS.items()}


@pytest.fixture(scope="module")
def local_sweep(synthetic_build: Path, tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp("sweep") / "local"
    return out, _sweep(synthetic_build, out, "--jobs", "2").stdout


def test_sweep_writes_the_table_and_the_run_folders(local_sweep) -> None:
    out, stdout = local_sweep
    table = (out / "table" / "table.csv").read_text().splitlines()
    rows = {ln.split(",")[0]: ln.split(",") for ln in table[1:]}
    assert set(rows) == {"ddqn", "idleness", "random"}
    assert rows["ddqn"][1:3] == ["2", "2"] and rows["idleness"][1:3] == ["0", "2"]
    for name in ("table.md", "paired.md", "learning_curves.png"):
        assert (out / "table" / name).is_file(), name
    assert "ddqn − idleness" in (out / "table" / "paired.md").read_text()  # the best heuristic
    for unit, f in OUTPUTS.items():
        assert (out / f).is_file(), unit
        assert f"started  {unit}" in stdout and f"finished {unit} in " in stdout
    for k in (0, 1):
        assert (out / f"train/ddqn-seed{k}/episodes.csv").is_file()
        assert json.loads((out / f"train/ddqn-seed{k}/run.json").read_text())["seed"] == k
        hashed = json.loads((out / f"eval/ddqn-seed{k}/run.json").read_text())["inputs_sha256"]
        assert str(out / f"train/ddqn-seed{k}/policy.pt") in hashed  # LABEL=RUN: its checkpoint
    assert (out / "episode_set.json").is_file() and (out / "logs/eval-heuristics.log").is_file()
    info = json.loads((out / "run.json").read_text())
    assert info["command"][-4:] == ["--out", str(out), "--jobs", "2"]
    assert "torch" in info["versions"]
    assert "sweep: 5 units: 5 ran, 0 skipped, 0 failed" in stdout


def test_rerun_finishes_only_what_is_missing(local_sweep, tmp_path: Path,
                                             synthetic_build: Path) -> None:  # fmt: skip
    """A deleted (or cut) evaluation is the only unit that runs again; the table is the same."""
    done, _ = local_sweep
    out = tmp_path / "local"
    shutil.copytree(done, out)  # copy2: the mtimes come along
    before = _mtimes(out)
    (out / OUTPUTS["eval/ddqn-seed1"]).unlink()
    stdout = _sweep(synthetic_build, out).stdout
    assert _ran(stdout) == {"eval/ddqn-seed1"}
    assert "1 ran, 4 skipped, 0 failed" in stdout
    after = _mtimes(out)
    assert {u for u in OUTPUTS if after[u] != before[u]} == {"eval/ddqn-seed1"}
    assert (out / "table/table.csv").read_text() == (done / "table/table.csv").read_text()
    assert (out / "table/paired.md").read_text() == (done / "table/paired.md").read_text()


def test_oracle_plan_joins_a_finished_sweep_in_a_unit_of_its_own(local_sweep,
                                                                  synthetic_build: Path) -> None:  # fmt: skip
    """The bound (minutes a shift) added to a finished sweep: the heuristics' unit stays
    finished, and oracle-plan is the one unit left to run."""
    from experiments.sweep import units

    done, _ = local_sweep
    found = units(done, scenario=synthetic_build, cpus={"ddqn": 1}, seeds=[0, 1],
                  sets=["env.traffic=none"], shifts=1, heuristics=["idleness", "random",
                  "oracle-plan"], episodes=2, seed=0)  # fmt: skip
    by_name = {u.name: u for u in found}
    assert by_name["eval/heuristics"].finished() == "metrics.json complete"
    oracle = by_name["eval/oracle-plan"]
    assert oracle.finished() is None and oracle.rows == {("oracle-plan", 0), ("oracle-plan", 1)}
    assert oracle.argv[oracle.argv.index("--policy") + 1 :][:2] == ("oracle-plan", "--scenario")
    assert [u.name for u in found if u.finished() is None] == ["eval/oracle-plan"]


@pytest.mark.slow
def test_a_retrained_run_is_evaluated_again(local_sweep, tmp_path: Path,
                                            synthetic_build: Path) -> None:  # fmt: skip
    """A deleted policy.pt: its run trains again (the same seed, the same policy), and its
    evaluation runs again since it evaluated the old file; nothing else runs."""
    done, _ = local_sweep
    out = tmp_path / "local"
    shutil.copytree(done, out)
    (out / OUTPUTS["train/ddqn-seed0"]).unlink()
    stdout = _sweep(synthetic_build, out).stdout
    assert _ran(stdout) == {"train/ddqn-seed0", "eval/ddqn-seed0"}
    assert "2 ran, 3 skipped, 0 failed" in stdout
    assert (out / "table/table.csv").read_text() == (done / "table/table.csv").read_text()


@pytest.mark.filterwarnings("ignore:Precision loss occurred:RuntimeWarning")  # 2 episodes
def test_sweep_on_ray_gives_the_same_table(local_sweep, tmp_path: Path, synthetic_build: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    ray = pytest.importorskip("ray")
    done, _ = local_sweep
    out = tmp_path / "ray"
    sigterm = signal.getsignal(signal.SIGTERM)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        assert main(_args(synthetic_build, out, "--ray")) == 0
    finally:
        ray.shutdown()
        signal.signal(signal.SIGTERM, sigterm)
    stdout = capsys.readouterr().out
    assert "sweep: 5 units: 5 ran, 0 skipped, 0 failed" in stdout
    assert "queued   train/ddqn-seed0 (1 CPU)" in stdout
    for name in ("table.csv", "paired.md"):
        assert (out / "table" / name).read_text() == (done / "table" / name).read_text(), name


def test_a_failed_unit_is_named_with_its_log_and_the_others_go_on(
    tmp_path: Path, synthetic_build: Path
) -> None:
    """Training in replay on a city with no recording fails; the heuristics still run."""
    out = tmp_path / "failing"
    cmd = [*PATROL, "agents", "sweep", "--scenario", str(synthetic_build), "--algo", "ddqn",
           "--seeds", "1", "--shifts", "1", "--set", "env.traffic=replay",
           "--heuristics", "random", "--episodes", "1", "--traffic", "none", "--out", str(out)]  # fmt: skip
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 1, res.stdout[-3000:] + res.stderr[-3000:]
    log = out / "logs" / "train-ddqn-seed0.log"
    assert f"failed   train/ddqn-seed0: exit 2; log {log}" in res.stdout
    assert "no traffic recording" in log.read_text()
    assert "blocked  eval/ddqn-seed0: train/ddqn-seed0 failed" in res.stdout
    assert "ran      eval/heuristics" in res.stdout and not (out / "table").exists()
    # a bad key is refused before any unit starts
    bad = subprocess.run([*cmd[:-2], "--out", str(tmp_path / "bad"), "--set", "optim.lrr=1"],
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert bad.returncode == 2 and "optim.lrr" in bad.stderr and "Traceback" not in bad.stderr
    assert not (tmp_path / "bad").exists()


def test_evaluation_is_finished_only_with_every_row_after_its_policy(tmp_path: Path) -> None:
    policy = tmp_path / "train" / "policy.pt"
    policy.parent.mkdir()
    policy.write_bytes(b"")
    ev = tmp_path / "eval"
    ev.mkdir()
    unit = Unit("eval/ddqn-seed0", ev, (), tmp_path / "log", needs="train/ddqn-seed0",
                rows=frozenset({("ddqn-seed0", 0), ("ddqn-seed0", 1)}), policy=policy)  # fmt: skip
    assert unit.finished() is None
    (ev / "metrics.json").write_text(json.dumps([{"policy": "ddqn-seed0", "episode": 0}]))
    assert unit.finished() is None  # cut: a killed evaluation keeps the rows it wrote
    (ev / "metrics.json").write_text('[{"policy": "ddqn-seed0", "episode": 0}, {"poli')
    assert unit.finished() is None
    rows = [{"policy": "ddqn-seed0", "episode": k} for k in (0, 1)]
    (ev / "metrics.json").write_text(json.dumps(rows))
    assert unit.finished() is None  # evaluated before the patrol's seconds per edge were kept
    (ev / "edge_time.csv").write_text("policy,episode,edge_id,seconds\n")
    assert unit.finished() == "metrics.json complete"
    # retrained after its evaluation
    os.utime(policy, ns=(policy.stat().st_atime_ns, (ev / "metrics.json").stat().st_mtime_ns + 1))
    assert unit.finished() is None


def test_training_resumes_from_a_checkpoint_and_restarts_without_one(tmp_path: Path) -> None:
    run = tmp_path / "ddqn-seed0"
    unit = Unit("train/ddqn-seed0", run, ("agents", "train"), tmp_path / "log")
    (run / "checkpoints" / ".frames-0000000100.tmp").mkdir(parents=True)  # killed mid-write
    assert unit.command() == ["agents", "train"] and not (run / "checkpoints").exists()
    ckpt = run / "checkpoints" / "frames-0000000100"
    ckpt.mkdir(parents=True)
    (ckpt / "state.pt").write_bytes(b"")
    (run / "checkpoints" / "latest").write_text(ckpt.name + "\n")
    assert unit.command() == ["agents", "train", "--resume"]
    assert unit.finished() is None
    (run / "policy.pt").write_bytes(b"")
    assert unit.finished() == "policy.pt"


def test_ray_missing_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    from experiments import sweep

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(sweep.RayNotInstalledError, match=r"pip install 'patrol-testbed\[ray\]'"):
        sweep.run_ray([], address=None, say=print)
