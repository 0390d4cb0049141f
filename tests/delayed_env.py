"""A picklable env factory whose env is slower than the others, for the process-parallel tests.

It lives in its own module (not in a test file) so that a spawned worker
unpickling it imports this and the env only, not torch and the test's imports.
"""

from __future__ import annotations

import time
from typing import Any

from patrol_sim.parallel import EnvFactory


class DelayedEnvFactory:
    """``factory()``'s env, which sleeps ``delay_s`` before each step and tags its info."""

    def __init__(self, factory: EnvFactory, *, delay_s: float, tag: int) -> None:
        self.factory = factory
        self.delay_s = delay_s
        self.tag = tag

    def __call__(self) -> _DelayedEnv:
        return _DelayedEnv(self.factory(), self.delay_s, self.tag)


class _DelayedEnv:
    """The real env, one ``delay_s`` slower per step; ``info["tag"]`` says which worker it is."""

    def __init__(self, env: Any, delay_s: float, tag: int) -> None:
        self.env = env
        self.delay_s = delay_s
        self.tag = tag

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        return obs, {**info, "tag": self.tag}

    def step(self, action: int) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        time.sleep(self.delay_s)
        obs, r, term, trunc, info = self.env.step(action)
        return obs, r, term, trunc, {**info, "tag": self.tag}

    def close(self) -> None:
        self.env.close()
