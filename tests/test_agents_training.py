"""`patrol agents train` end to end: smoke runs, kill-and-resume, checkpoints that fail clearly."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from agents import checkpoint
from agents.checkpoint import CheckpointError
from agents.config import ConfigError, load_config
from agents.evaluate import LearnedPolicy
from patrol_sim.env import PatrolEnv
from patrol_sim.traffic import record_traffic

PATROL = [sys.executable, "-m", "experiments.cli"]
TINY = {
    "dqn": ["collector.total_frames=200", "buffer.learning_starts=50"],
    "ddqn": ["collector.total_frames=200", "buffer.learning_starts=50"],
    "ppo": ["collector.total_frames=200", "optim.frames_per_batch=64", "optim.minibatch_size=32"],
    "a2c": ["collector.total_frames=200", "optim.frames_per_batch=32"],
}


def _train(scenario: Path, run_dir: Path, algo: str, *sets: str, resume: bool = False):
    cmd = [*PATROL, "agents", "train", "--algo", algo, "--scenario", str(scenario),
           "--run-dir", str(run_dir), "--set", "logger.progress=false", "env.traffic=none",
           *sets]  # fmt: skip
    return cmd + (["--resume"] if resume else [])


@pytest.fixture(scope="module")
def tiny_ddqn(synthetic_build: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    run = tmp_path_factory.mktemp("agents") / "ddqn-seed0"
    subprocess.run(_train(synthetic_build, run, "ddqn", *TINY["ddqn"]), check=True, timeout=300)
    return run


@pytest.mark.parametrize(
    "algo",
    [
        pytest.param("dqn", marks=pytest.mark.slow),
        "ppo",
        pytest.param("a2c", marks=pytest.mark.slow),
    ],
)
def test_train_smoke(synthetic_build: Path, tmp_path: Path, algo: str) -> None:
    run = tmp_path / f"{algo}-seed0"
    res = subprocess.run(_train(synthetic_build, run, algo, *TINY[algo]), capture_output=True,
                         text=True, timeout=300)  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    _check_run(run, algo)


def test_train_smoke_ddqn(tiny_ddqn: Path) -> None:
    _check_run(tiny_ddqn, "ddqn")


@pytest.fixture(scope="module")
def midnight_recorded(synthetic_build: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of the synthetic city with a traffic recording of its MIDNIGHT shift only."""
    dst = tmp_path_factory.mktemp("replay") / "synthetic"
    shutil.copytree(synthetic_build, dst)
    record_traffic(dst, shifts=["MIDNIGHT"], period_s=600, seed=0)
    return dst


def test_train_in_replay_and_refuse_a_missing_recording(
    midnight_recorded: Path, synthetic_build: Path, tmp_path: Path
) -> None:
    """The default training traffic is the recording; no recording is the env's clear error."""
    run = tmp_path / "ddqn-replay"
    sets = [*TINY["ddqn"], "env.traffic=replay", "env.shift=MIDNIGHT"]
    res = subprocess.run(_train(midnight_recorded, run, "ddqn", *sets), capture_output=True,
                         text=True, timeout=300)  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    _check_run(run, "ddqn")
    assert checkpoint.load(run)["config"]["env"]["traffic"] == "replay"
    for scenario, expected in [
        (midnight_recorded, "has shifts ['MIDNIGHT'], not EVENING"),
        (synthetic_build, "no traffic recording for traffic='replay'"),
    ]:
        res = subprocess.run(_train(scenario, tmp_path / "refused", "ddqn", *TINY["ddqn"],
                                    "env.traffic=replay"), capture_output=True, text=True,
                             timeout=300)  # fmt: skip
        assert res.returncode == 2, res.stderr[-2000:]
        assert expected in res.stderr and "patrol nets traffic" in res.stderr
        assert "Traceback" not in res.stderr
        assert not (tmp_path / "refused").exists()  # a refused run leaves no folder behind
    assert load_config("ddqn").env.traffic == "replay"
    with pytest.raises(ConfigError, match="env.traffic must be one of"):
        load_config("ddqn", overrides=["env.traffic=meso"])


def _check_run(run: Path, algo: str) -> None:
    for name in ("config.yaml", "run.json", "updates.csv", "policy.pt"):
        assert (run / name).is_file(), name
    state = checkpoint.load(run)
    assert state["algo"] == algo and state["progress"]["frames"] == 200
    assert state["layout"]["n_actions"] == 14 and state["layout"]["obs_mode"] == "local"
    with (run / "updates.csv").open() as fh:
        assert len(list(csv.DictReader(fh))) >= 1


def _rows(path: Path, drop: tuple[str, ...] = ()) -> list[dict[str, str]]:
    with path.open() as fh:
        return [{k: v for k, v in r.items() if k not in drop} for r in csv.DictReader(fh)]


@pytest.mark.slow
def test_kill_and_resume_gives_the_same_next_updates(synthetic_build: Path, tmp_path: Path) -> None:
    sets = ["collector.total_frames=1400", "buffer.learning_starts=100", "optim.utd=0.5",
            "loss.hard_update_every=50", "logger.checkpoint_every_frames=100",
            "logger.log_every_updates=1", "buffer.size=600"]  # fmt: skip
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    subprocess.run(_train(synthetic_build, whole, "ddqn", *sets), check=True, timeout=300)

    proc = subprocess.Popen(_train(synthetic_build, killed, "ddqn", *sets), start_new_session=True)
    try:
        while checkpoint.latest_checkpoint(killed) is None:
            assert proc.poll() is None, "the run ended before its first checkpoint"
            time.sleep(0.02)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the trainer and its worker
        proc.wait()
    assert not (killed / "policy.pt").exists(), "killed too late: the run had finished"
    ckpt = checkpoint.load(checkpoint.latest_checkpoint(killed) / "state.pt")
    at = ckpt["progress"]["updates"]

    res = subprocess.run(_train(synthetic_build, killed, "ddqn", *sets, resume=True),
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    a, b = _rows(whole / "updates.csv"), _rows(killed / "updates.csv")
    assert len(a) == len(b) >= at + 100
    assert a[at : at + 100] == b[at : at + 100]  # the next 100 updates, loss for loss
    assert a == b
    drop = ("wall_s",)
    assert _rows(whole / "episodes.csv", drop) == _rows(killed / "episodes.csv", drop)
    wa, wb = (checkpoint.load(r / "policy.pt")["model"] for r in (whole, killed))
    assert all(torch.equal(wa[k], wb[k]) for k in wa)


def test_unknown_algorithm_and_config_keys_are_clear_errors(synthetic_build: Path) -> None:
    res = subprocess.run([*PATROL, "agents", "train", "--algo", "sac", "--scenario",
                          str(synthetic_build)], capture_output=True, text=True, timeout=120)  # fmt: skip
    assert res.returncode == 2
    assert "unknown algorithm 'sac'" in res.stderr and "Traceback" not in res.stderr
    with pytest.raises(ConfigError, match=r"optim\.lrr"):
        load_config("ppo", overrides=["optim.lrr=1e-3"])
    with pytest.raises(ConfigError, match=r"buffer\.size must be int"):
        load_config("dqn", overrides=["buffer.size=large"])
    with pytest.raises(ConfigError, match="not KEY=VALUE"):
        load_config("dqn", overrides=["optim.lr"])


def test_truncated_and_foreign_checkpoints_are_refused(
    tiny_ddqn: Path, synthetic_build: Path, tmp_path: Path
) -> None:
    data = (tiny_ddqn / "policy.pt").read_bytes()
    cut = tmp_path / "cut.pt"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="truncated"):
        checkpoint.load(cut)
    foreign = tmp_path / "foreign.pt"
    torch.save({"weight": torch.zeros(2)}, foreign)
    with pytest.raises(CheckpointError, match="not a patrol-agents checkpoint"):
        checkpoint.load(foreign)
    with pytest.raises(CheckpointError, match="no policy.pt"):
        checkpoint.load(tmp_path)
    res = subprocess.run([*PATROL, "agents", "evaluate", "--policy", str(cut), "--episodes", "1",
                          "--scenario", str(synthetic_build)],
                         capture_output=True, text=True, timeout=120, cwd=tmp_path)  # fmt: skip
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert f"{cut} cannot be read as a checkpoint" in res.stderr


def test_checkpoint_with_another_layout_is_refused(tiny_ddqn: Path, synthetic_build: Path) -> None:
    agent = LearnedPolicy(tiny_ddqn)
    wider = PatrolEnv(synthetic_build, k_slots=7)
    paper = PatrolEnv(synthetic_build, obs_mode="paper")
    try:
        with pytest.raises(CheckpointError, match=r"k_slots: checkpoint 6, scenario 7"):
            agent.reset(wider)
        with pytest.raises(
            CheckpointError, match=r"obs_mode: checkpoint 'local', scenario 'paper'"
        ):
            agent.reset(paper)
        # a paper-mode agent from another city: its junction one-hot does not fit
        other = {**checkpoint.env_layout(paper), "scenario": "elsewhere", "junctions": 3080}
        with pytest.raises(CheckpointError, match=r"junctions: checkpoint 3080, scenario 256"):
            checkpoint.check_layout(other, checkpoint.env_layout(paper), path="x.pt")
        # a checkpoint from before action spaces were parts was trained in `slots`
        old = {k: v for k, v in agent.layout.items() if k != "action_space"}
        checkpoint.check_layout(old, agent.layout, path="x.pt")
        with pytest.raises(
            CheckpointError, match=r"action_space: checkpoint 'slots', scenario 'drive'"
        ):
            checkpoint.check_layout(old, agent.layout | {"action_space": "drive"}, path="x.pt")
        # and on the network's risk scale: a scale-free `targets` agent is not evaluated on it
        old = {k: v for k, v in agent.layout.items() if k != "target_scale"}
        checkpoint.check_layout(old, agent.layout | {"target_scale": "network"}, path="x.pt")
        with pytest.raises(
            CheckpointError, match=r"target_scale: checkpoint 'decision', scenario 'network'"
        ):
            checkpoint.check_layout(agent.layout | {"target_scale": "decision"}, agent.layout,
                                    path="x.pt")  # fmt: skip
    finally:
        wider.close()
        paper.close()


def test_an_agent_trains_in_the_targets_action_space_and_keeps_to_it(
    synthetic_build: Path, tmp_path: Path
) -> None:
    run = tmp_path / "ddqn-targets"
    res = subprocess.run(_train(synthetic_build, run, "ddqn", "collector.total_frames=60",
                                "buffer.learning_starts=20", "env.action_space=targets"),
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    assert json.loads((run / "run.json").read_text())["action_space"] == "targets"
    assert "action_space: targets" in (run / "config.yaml").read_text()
    agent = LearnedPolicy(run)
    assert agent.layout["action_space"] == "targets" and agent.layout["n_actions"] == 6
    slots = PatrolEnv(synthetic_build)
    try:
        with pytest.raises(
            CheckpointError, match=r"action_space: checkpoint 'targets', scenario 'slots'"
        ):
            agent.reset(slots)
    finally:
        slots.close()
    with pytest.raises(ConfigError, match="env.action_space must be one of"):
        load_config("ddqn", overrides=["env.action_space=turns"])


def test_training_without_risk_tables_is_refused_naming_the_risk_command(
    synthetic_copy: Path, tmp_path: Path
) -> None:
    """No risk tables: refused before any run folder exists, naming `patrol data risk`."""
    (synthetic_copy / "risk" / "edge_risk.parquet").unlink()
    run = tmp_path / "refused"
    res = subprocess.run(_train(synthetic_copy, run, "ddqn", *TINY["ddqn"]), capture_output=True,
                         text=True, timeout=300)  # fmt: skip
    assert res.returncode == 2, res.stderr[-2000:]
    assert "edge_risk.parquet: risk table missing" in res.stderr
    assert "patrol data risk --scenario-dir" in res.stderr and "patrol city add" in res.stderr
    assert not run.exists()
