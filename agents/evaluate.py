"""One evaluation path for heuristics and trained agents, on one saved episode set.

``evaluate(["risk-tour", "runs/agents/ddqn-s0"], episodes, scenario)`` drives
every policy through exactly the episodes of the :class:`EpisodeSet` (same
date, start edge and seed — so the same traffic and incidents), in worker
processes (libsumo is one simulation per process), and returns one row of
``info["episode"]`` metrics per (policy, episode): every comparison is paired.

A policy is a heuristic's name (``agents.baselines.POLICIES``) or a checkpoint
(a run folder, a checkpoint folder, or a ``.pt`` file), optionally labelled
``LABEL=PATH``. A trained agent acts greedily (its best valid action).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from agents import checkpoint
from agents.baselines import POLICIES, PatrolView, Policy, make_policy
from agents.collect import obs_td
from agents.episodes import EpisodeSet

ACT_MODES = ("auto", "greedy", "sample")


class LearnedPolicy:
    """A trained agent behind the heuristics' ``Policy`` interface.

    ``act``: ``greedy`` takes the best valid action; ``sample`` draws from the
    policy, seeded by the episode (reproducible, and the same draws for every
    evaluation of that episode); ``auto`` is greedy for DQN and DDQN, whose policy
    *is* the argmax, and sampling for PPO and A2C, whose trained policy is the
    distribution — its most probable action alone can circle a block for ever.
    """

    def __init__(self, path: str | Path, *, name: str | None = None, act: str = "auto") -> None:
        from agents import actor_critic, dqn

        self.path = checkpoint.resolve(path)
        state = checkpoint.load(self.path)
        self.algo = str(state["algo"])
        self.layout = dict(state["layout"])
        self.name = name or f"{self.algo}-seed{state['config']['seed']}"
        build = dqn.load_actor if self.algo in ("dqn", "ddqn") else actor_critic.load_actor
        self.actor: TensorDictModuleBase = build(state)
        if act not in ACT_MODES:
            raise ValueError(f"act must be one of {ACT_MODES}, not {act!r}")
        self.sample = act == "sample" or (act == "auto" and self.algo in ("ppo", "a2c"))

    def reset(self, env: PatrolView) -> None:
        checkpoint.check_layout(self.layout, checkpoint.env_layout(env), path=self.path)
        if self.sample:
            torch.manual_seed(env.sumo_seed)  # the episode's own seed: the same draws each time

    def act(self, obs: dict[str, np.ndarray], env: PatrolView) -> int:
        mode = ExplorationType.RANDOM if self.sample else ExplorationType.DETERMINISTIC
        with torch.no_grad(), set_exploration_type(mode):
            return int(self.actor(obs_td(obs))["action"])


def load_policy(spec: str, *, seed: int = 0, act: str = "auto") -> Policy:
    """A heuristic by name, or ``[LABEL=]CHECKPOINT`` (acting as ``act`` says)."""
    if spec in POLICIES:
        return make_policy(spec, seed=seed)
    label, sep, path = spec.partition("=")
    if not sep:
        label, path = "", spec
    if not Path(path).exists():
        msg = f"policy {spec!r} is neither a heuristic ({sorted(POLICIES)}) nor an existing checkpoint"
        raise ValueError(msg)
    return LearnedPolicy(path, name=label or None, act=act)


# what a row of :func:`play` carries beside its metrics (the evaluation writes them apart)
EDGE_SECONDS = "edge_seconds"  # {edge id: seconds the patrol spent on it}, edges with time only
INCIDENT_POINTS = "incident_points"  # [(x, y, severity)] of the episode's incidents, net metres


def play(env: Any, policy: Policy, episodes: EpisodeSet, k: int) -> dict[str, Any]:
    """Episode ``k`` of the set with ``policy``: the row of metrics, with where the patrol
    spent its time (:data:`EDGE_SECONDS`) and where the incidents were (:data:`INCIDENT_POINTS`).

    With ``sumo_output`` set on the env, the episode's SUMO files are
    ``<sumo_output>/<policy>/<k>.fcd.xml`` and ``.tripinfo.xml``, and the row names them.
    """
    t0 = time.perf_counter()
    ep = episodes.episodes[k]
    options = {**episodes.options(k), "episode_tag": f"{policy.name}/{k}"}
    obs, info = env.reset(seed=ep.seed, options=options)
    policy.reset(env)
    while "episode" not in info:
        obs, _, _, _, info = env.step(policy.act(obs, env))
    seconds, inc = env.edge_seconds(), env.incidents
    return {
        "policy": policy.name, "episode": k, "seed": ep.seed, **info["episode"],
        "wall_s": time.perf_counter() - t0,
        EDGE_SECONDS: {env.road.ids[j]: float(seconds[j]) for j in np.flatnonzero(seconds)},
        INCIDENT_POINTS: [(float(x), float(y), float(w))
                          for x, y, w in zip(inc.x, inc.y, inc.severity, strict=True)],
    }  # fmt: skip


_WORKER: dict[str, Any] = {}


def _init_worker(scenario: str, settings: dict[str, Any], episodes: EpisodeSet) -> None:
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = "1"
    torch.set_num_threads(1)
    from patrol_sim.env import PatrolEnv

    _WORKER.update(
        env=PatrolEnv(scenario, **settings), scenario=scenario, settings=settings,
        episodes=episodes, policies={},
    )  # fmt: skip


def action_space(policy: Policy) -> str:
    """The action space a policy acts in: a checkpoint's own; the heuristics', ``slots``."""
    if isinstance(policy, LearnedPolicy):
        return str(checkpoint.layout_value(policy.layout, "action_space"))
    return "slots"


def env_for(env: Any, scenario: str | Path, settings: dict[str, Any], policy: Policy) -> Any:
    """``env`` where it acts in ``policy``'s action space; otherwise ``env`` closed and one
    that does made (libsumo: one simulation per process)."""
    want = action_space(policy)
    if env is not None and env.cfg.action_space == want:
        return env
    from patrol_sim.env import PatrolEnv

    if env is not None:
        env.close()
    return PatrolEnv(scenario, **{**settings, "action_space": want})


def _env_for(policy: Policy) -> Any:
    """The worker's env, made again for another action space."""
    _WORKER["env"] = env_for(_WORKER["env"], _WORKER["scenario"], _WORKER["settings"], policy)
    return _WORKER["env"]


def _run_job(job: tuple[str, int, str, int]) -> dict[str, Any]:
    spec, seed, act, k = job
    policies = _WORKER["policies"]
    if spec not in policies:
        policies[spec] = load_policy(spec, seed=seed, act=act)
    return play(_env_for(policies[spec]), policies[spec], _WORKER["episodes"], k)


def evaluate(
    policies: list[str],
    episodes: EpisodeSet,
    scenario: str | Path,
    *,
    n: int | None = None,
    workers: int = 1,
    seed: int = 0,
    act: str = "auto",
    env_overrides: dict[str, Any] | None = None,
) -> Iterator[dict[str, Any]]:
    """Rows of every policy on the first ``n`` episodes of the set (all by default), as they finish.

    Every policy is loaded and every checkpoint checked against the scenario here
    first, so a bad name or a checkpoint that does not fit fails before any worker
    starts. The env takes the checkpoints' ``obs_mode``, ``k_slots`` and ``target_scale`` unless
    ``env_overrides`` sets them, and each policy's action space (:func:`action_space`).
    """
    loaded = [load_policy(spec, seed=seed, act=act) for spec in policies]
    learned = [p for p in loaded if isinstance(p, LearnedPolicy)]
    settings = env_settings(learned, episodes, env_overrides)
    if learned:
        from patrol_sim.env import PatrolEnv

        for p in learned:
            env = PatrolEnv(scenario, **{**settings, "action_space": action_space(p)})
            try:
                checkpoint.check_layout(p.layout, checkpoint.env_layout(env), path=p.path)
            finally:
                env.close()
    n = len(episodes.episodes) if n is None else min(n, len(episodes.episodes))
    jobs = [(spec, seed, act, k) for spec in policies for k in range(n)]
    ctx = mp.get_context("spawn")
    with ctx.Pool(
        max(1, min(workers, len(jobs))),
        initializer=_init_worker,
        initargs=(str(scenario), settings, episodes),
    ) as pool:
        yield from pool.imap(_run_job, jobs)


def env_settings(
    learned: list[LearnedPolicy], episodes: EpisodeSet, overrides: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The evaluation env's settings: the episode set's, the checkpoints' layout, overrides."""
    settings = {"shift": episodes.shift, **episodes.env, **(overrides or {})}
    for key in ("obs_mode", "k_slots", "target_scale"):
        values = {checkpoint.layout_value(p.layout, key) for p in learned}
        if key in settings or not values:
            continue
        if len(values) > 1:
            msg = f"the checkpoints were trained with different {key} ({sorted(values)}): evaluate them apart"
            raise checkpoint.CheckpointError(msg)
        settings[key] = values.pop()
    return settings
