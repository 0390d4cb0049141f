"""A TorchRL-native view of PatrolEnv (specs with the action mask) for the agents.

Native ``EnvBase`` rather than ``GymWrapper``: the mask is a boolean spec
(``action_mask``) that ``QValueModule(action_mask_key=...)`` and the
``ActionMask`` transform read directly, and ``elapsed_s`` (simulated seconds of
the macro step) travels with each transition for semi-MDP discounting.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from patrol_sim.env import EnvConfig, PatrolEnv


class TorchPatrolEnv(EnvBase):
    def __init__(
        self,
        scenario: str | Path,
        config: EnvConfig | None = None,
        *,
        device: str | torch.device = "cpu",
        **overrides: Any,
    ) -> None:
        super().__init__(device=device, batch_size=torch.Size([]))
        self.env = PatrolEnv(scenario, config, **overrides)
        n = self.env.n_actions
        dim = self.env.obs_dim
        self.observation_spec = Composite(
            observation=Unbounded(shape=(dim,), dtype=torch.float32, device=self.device),
            action_mask=Binary(n=n, shape=(n,), dtype=torch.bool, device=self.device),
            elapsed_s=Unbounded(shape=(1,), dtype=torch.float32, device=self.device),
            shape=(),
        )
        self.action_spec = Categorical(n=n, shape=(), dtype=torch.int64, device=self.device)
        self.reward_spec = Unbounded(shape=(1,), dtype=torch.float32, device=self.device)
        flag = Categorical(n=2, shape=(1,), dtype=torch.bool, device=self.device)
        self.done_spec = Composite(
            done=flag.clone(), terminated=flag.clone(), truncated=flag.clone(), shape=()
        )
        self._seed: int | None = None
        self.last_info: dict[str, Any] = {}

    def _obs_td(self, obs: dict[str, np.ndarray], elapsed: float) -> dict[str, torch.Tensor]:
        return {
            "observation": torch.as_tensor(obs["observation"], device=self.device),
            "action_mask": torch.as_tensor(obs["action_mask"].astype(bool), device=self.device),
            "elapsed_s": torch.tensor([elapsed], dtype=torch.float32, device=self.device),
        }

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        seed, self._seed = self._seed, None
        obs, info = self.env.reset(seed=seed)
        self.last_info = info
        td = self._obs_td(obs, 0.0)
        false = torch.zeros(1, dtype=torch.bool, device=self.device)
        td.update(done=false.clone(), terminated=false.clone(), truncated=false.clone())
        return TensorDict(td, batch_size=[], device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = int(tensordict["action"].reshape(-1)[0].item())
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.last_info = info
        td = self._obs_td(obs, info["elapsed_s"])
        td.update(
            reward=torch.tensor([reward], dtype=torch.float32, device=self.device),
            done=torch.tensor([terminated or truncated], device=self.device),
            terminated=torch.tensor([terminated], device=self.device),
            truncated=torch.tensor([truncated], device=self.device),
        )
        return TensorDict(td, batch_size=[], device=self.device)

    def _set_seed(self, seed: int | None) -> None:
        self._seed = seed

    def close(self, *, raise_if_closed: bool = True) -> None:
        self.env.close()
        super().close(raise_if_closed=raise_if_closed)
