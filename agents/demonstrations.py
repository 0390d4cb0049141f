"""Demonstrations: the risk tour driven through the learner's own env, as its transitions.

A warm start (``warm_start`` in the config, docs/agents.md "Warm starts") first
drives ``warm_start.shifts`` training shifts with the demonstrator, in the very
env the learner trains in (its scenario, traffic, observation and action
space, the training dates only), and records each decision as the learner's
transition (``agents.collect.transition``) with the demonstrator's action in the
learner's action space:

- ``targets``: slot 0, which *is* the risk tour's choice (patrol_sim/actions/targets.py);
- ``slots``: the exit the tour's path takes, no scan (the tour's own action);
- ``drive``: that exit's slot.

The shifts are seeded from their own stream, (run seed, :data:`DEMO_WORKER`, k),
apart from the learner's workers'. Each transition also carries its episode and its
discounted return-to-go (γ^(Δt/τ) per step, as the learner discounts), which the
actor-critic's critic is fitted to. The folder ``<run>/demonstrations/`` holds the
transitions as a TensorDict memmap (``transitions/``) and ``episodes.json``: one row
per shift (reset seed, date, start edge, decisions, return).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict

from agents.baselines import make_policy
from agents.collect import (
    STEPS_KEY,
    Transition,
    env_settings,
    obs_td,
    stack_transitions,
    transition,
)
from agents.config import TrainConfig
from agents.episodes import TrainingEnvFactory, episode_seed

DEMO_WORKER = -1
"""the demonstrator's place in the episode seed schedule (the learner's workers are 0 … n−1)"""
EPISODE_KEY = "demo_episode"
RETURN_KEY = "demo_return"
"""the discounted return-to-go from a demonstration state (the critic's target)"""
FOLDER = "demonstrations"


def demo_action(space: str, tour: Any, obs: dict[str, Any], env: Any) -> int:
    """The risk tour's decision in the learner's action space."""
    if space == "targets":
        return 0
    a = int(tour.act(obs, env))  # slots: 2 · exit slot (the tour never scans or dwells)
    return a if space == "slots" else a // 2


def gamma_of(cfg: TrainConfig) -> float:
    return float(cfg.loss.gamma)  # type: ignore[attr-defined]  # both learners' loss sections


def returns_to_go(rows: list[Transition], gamma: float) -> list[float]:
    """G_t = r_t + γ^(steps_t) · G_{t+1} along one shift (no bootstrap past its end)."""
    out, g = [], 0.0
    for tr in reversed(rows):
        steps = float(tr[STEPS_KEY]) if STEPS_KEY in tr else 1.0
        g = float(tr["next", "reward"]) + gamma**steps * g
        out.append(g)
    return out[::-1]


def record(cfg: TrainConfig, run_dir: str | Path) -> TensorDict:
    """Drive the demonstrator for ``warm_start.shifts`` training shifts; save and return them."""
    ws = cfg.warm_start
    if ws.source != "risk-tour":
        raise ValueError(f"warm_start.source {ws.source!r} has no demonstrator to record")
    space = cfg.env.action_space
    tau_s = cfg.semi_mdp.tau_s if cfg.semi_mdp.enabled else None
    env = TrainingEnvFactory(cfg.env.scenario, env_settings(cfg), cfg.seed, DEMO_WORKER)()
    tour = make_policy(ws.source)
    rows: list[Transition] = []
    episodes: list[dict[str, Any]] = []
    try:
        for k in range(ws.shifts):
            obs, _ = env.reset()
            base: Any = env.unwrapped  # the PatrolEnv under the seed schedule
            tour.reset(base)
            shift: list[Transition] = []
            done = False
            while not done:
                td = obs_td(obs)
                td["action"] = torch.tensor(demo_action(space, tour, obs, base))
                obs, r, terminated, truncated, info = env.step(int(td["action"]))
                reward = float(r)
                shift.append(transition(td, obs, reward, terminated, truncated, info, tau_s=tau_s))
                done = terminated or truncated
            for tr, g in zip(shift, returns_to_go(shift, gamma_of(cfg)), strict=True):
                tr[EPISODE_KEY] = torch.tensor([k])
                tr[RETURN_KEY] = torch.tensor([g], dtype=torch.float32)
            rows += shift
            episodes.append({
                "episode": k, "reset_seed": episode_seed(cfg.seed, DEMO_WORKER, k),
                "date": base.date.isoformat(), "start_edge": base.start_edge,
                "decisions": len(shift), "return": sum(float(t["next", "reward"]) for t in shift),
            })  # fmt: skip
    finally:
        env.close()
    demos = stack_transitions(rows)
    folder = Path(run_dir) / FOLDER
    folder.mkdir(parents=True, exist_ok=True)
    demos.memmap(folder / "transitions")
    meta = {"source": ws.source, "action_space": space, "episodes": episodes}
    (folder / "episodes.json").write_text(json.dumps(meta, indent=1))
    return demos


def load(run_dir: str | Path) -> tuple[TensorDict, dict[str, Any]]:
    """The saved demonstrations of a run: (transitions, ``episodes.json``)."""
    folder = Path(run_dir) / FOLDER
    meta_path = folder / "episodes.json"
    if not meta_path.is_file() or not (folder / "transitions").is_dir():
        msg = f"{folder}: no demonstrations (episodes.json and transitions/) — record them first"
        raise FileNotFoundError(msg)
    demos = TensorDict.load_memmap(folder / "transitions").to_tensordict()
    return demos, json.loads(meta_path.read_text())


def prepare(cfg: TrainConfig, run_dir: str | Path) -> TensorDict:
    """The run's demonstrations: the saved ones (a resumed run), else recorded now."""
    if (Path(run_dir) / FOLDER / "episodes.json").is_file():
        demos, meta = load(run_dir)
        if meta["source"] != cfg.warm_start.source or meta["action_space"] != cfg.env.action_space:
            msg = (
                f"{Path(run_dir) / FOLDER}: demonstrations of {meta['source']!r} in "
                f"{meta['action_space']!r}, but the config asks for {cfg.warm_start.source!r} in "
                f"{cfg.env.action_space!r}: use another --run-dir"
            )
            raise ValueError(msg)
        return demos
    return record(cfg, run_dir)


def transition_keys(demos: TensorDict) -> list[Any]:
    """The keys a demonstration shares with the learner's own transitions."""
    extra = {EPISODE_KEY, RETURN_KEY}
    return [k for k in demos.keys(include_nested=True, leaves_only=True) if k not in extra]
