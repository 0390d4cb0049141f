"""Experience from N free-running worker processes, as TorchRL transitions.

Each worker steps its own SUMO (``ProcessVectorEnv``); the learner acts for a
worker as soon as its macro step is done, so no worker waits for the slowest
decision of the others (a dwell is 300 simulated seconds, a block a few), and
the learner's updates overlap the workers' simulation. ``patrol bench run
--only train`` measures this against TorchRL's lockstep collectors' model of
one synchronous batch per step.

A transition is a TensorDict in TorchRL's layout: ``observation``,
``action_mask``, ``action`` (and whatever the policy wrote, e.g. log-probs),
``("next", …)`` with ``observation``, ``action_mask``, ``reward``, ``done``,
``terminated``, ``truncated`` and ``elapsed_s``, and — with semi-MDP
discounting on — ``steps_to_next_obs = elapsed_s / τ``, which TorchRL's value
estimators use as the power of γ.

A transition travels as a flat dict of tensors keyed like TensorDict's nested keys
(``("next", "reward")``), not as a TensorDict of its own: building, cloning and
stacking one TensorDict per decision cost more than the learner's arithmetic
(docs/benchmarks.md, "Where a training decision's time goes").
:func:`stack_transitions` makes one TensorDict of a batch, one ``torch.stack`` per
key, for the replay buffer's ``extend`` or the value estimator.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import NestedKey, TensorDict

from agents.config import TrainConfig
from agents.episodes import TrainingEnvFactory, split_dates
from patrol_sim.parallel import ProcessVectorEnv

STEPS_KEY = "steps_to_next_obs"
Transition = dict[NestedKey, torch.Tensor]
"""one decision's experience: TensorDict's leaf keys (``("next", "reward")``) to tensors"""


def env_settings(cfg: TrainConfig, *, dates: list[str] | None = None) -> dict[str, Any]:
    """PatrolEnv keyword settings of a training config (training dates by default)."""
    e = cfg.env
    if dates is None:
        dates, _ = split_dates(e.scenario, e.holdout_days)
    settings: dict[str, Any] = {
        "obs_mode": e.obs_mode,
        "action_space": e.action_space,
        "target_scale": e.target_scale,
        "shift": e.shift,
        "k_slots": e.k_slots,
        "traffic": e.traffic,
        "incidents": e.incidents,
        "dates": dates,
    }
    if e.telemetry_noise != 1.0:
        from patrol_sim.telemetry import TelemetryConfig

        settings["telemetry"] = TelemetryConfig().scaled(e.telemetry_noise)
    return settings


def obs_td(obs: dict[str, np.ndarray]) -> TensorDict:
    return TensorDict(
        {
            "observation": torch.as_tensor(obs["observation"], dtype=torch.float32),
            "action_mask": torch.as_tensor(np.asarray(obs["action_mask"], dtype=bool)),
        },
        batch_size=[],
    )


def transition(
    td: TensorDict,
    obs: dict[str, np.ndarray],
    reward: float,
    terminated: bool,
    truncated: bool,
    info: dict[str, Any],
    *,
    tau_s: float | None,
) -> Transition:
    """The transition from ``td`` (observation + the policy's outputs) to the step's result."""
    done = terminated or truncated
    final = info.get("final_info", info) if done else info
    nxt = final["final_obs"] if done else obs
    elapsed = float(final["elapsed_s"])
    out: Transition = dict(td.items(include_nested=True, leaves_only=True))
    out.update({
        ("next", "observation"): torch.as_tensor(nxt["observation"], dtype=torch.float32),
        ("next", "action_mask"): torch.as_tensor(np.asarray(nxt["action_mask"], dtype=bool)),
        ("next", "reward"): torch.tensor([reward], dtype=torch.float32),
        ("next", "done"): torch.tensor([done]),
        ("next", "terminated"): torch.tensor([terminated]),
        ("next", "truncated"): torch.tensor([truncated]),
        ("next", "elapsed_s"): torch.tensor([elapsed], dtype=torch.float32),
    })  # fmt: skip
    if tau_s is not None:
        out[STEPS_KEY] = torch.tensor([elapsed / tau_s], dtype=torch.float32)
    return out


def stack_transitions(rows: list[Transition]) -> TensorDict:
    """The TensorDict ``[len(rows)]`` of these transitions, in their order."""
    if not rows:
        raise ValueError("stack_transitions needs at least one transition")
    stacked = {key: torch.stack([r[key] for r in rows]) for key in rows[0]}
    return TensorDict(stacked, batch_size=[len(rows)])


def saved_transition(saved: dict[Any, Any]) -> Transition:
    """A transition as a checkpoint holds it: flat (this layout) or nested (``to_dict()``)."""
    return dict(TensorDict(saved, batch_size=[]).items(include_nested=True, leaves_only=True))


class Workers:
    """``cfg.collector.workers`` training envs, each in its own process, each free-running.

    ``first_episodes[i]`` is the episode number worker ``i`` starts at (a resumed
    run continues the seed schedule where it stopped).
    """

    def __init__(self, cfg: TrainConfig, *, first_episodes: list[int] | None = None) -> None:
        n = cfg.collector.workers
        if n < 1:
            raise ValueError(f"collector.workers must be >= 1, got {n}")
        firsts = first_episodes or [0] * n
        settings = env_settings(cfg)
        factories = [
            TrainingEnvFactory(cfg.env.scenario, settings, cfg.seed, i, firsts[i]) for i in range(n)
        ]
        self.n = n
        self.tau_s = cfg.semi_mdp.tau_s if cfg.semi_mdp.enabled else None
        self.venv = ProcessVectorEnv(factories, n)
        self.obs: list[TensorDict] = []
        self.episode_index = list(firsts)
        self._pending: dict[int, TensorDict] = {}

    def reset(self) -> list[TensorDict]:
        """Start every worker's first episode; returns the observations to act on."""
        results = self.venv.reset()
        self.obs = [obs_td(obs) for obs, _ in results]
        self.episode_index = [int(info["episode_index"]) for _, info in results]
        return self.obs

    def send(self, i: int, td: TensorDict) -> None:
        """Worker ``i`` takes ``td["action"]``; ``td`` (with the policy's outputs) is kept."""
        self._pending[i] = td
        self.venv.send(i, int(td["action"]))

    def poll(self, timeout: float | None = None) -> list[tuple[int, Transition, dict | None]]:
        """[(worker, transition, episode metrics if that step ended an episode)].

        After an episode's end the worker has already reset: ``self.obs[i]`` is the
        next episode's first observation.
        """
        out = []
        for i, (obs, reward, terminated, truncated, info) in self.venv.poll(timeout):
            tr = transition(
                self._pending.pop(i), obs, reward, terminated, truncated, info, tau_s=self.tau_s
            )
            self.obs[i] = obs_td(obs)
            metrics = None
            if terminated or truncated:
                metrics = dict(info["final_info"]["episode"])
                self.episode_index[i] = int(info["episode_index"])
            out.append((i, tr, metrics))
        return out

    def close(self) -> None:
        self.venv.close()

    def __enter__(self) -> Workers:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
