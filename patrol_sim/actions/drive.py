"""``drive``: ``Discrete(K)`` — an exit of the coming junction, nothing else.

No scan and no dwell: the ablation of ``slots`` that asks what scanning and
dwelling add. An invalid action is mapped to the nearest valid exit and counted.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from patrol_sim.actions.base import ActionSpace, Choice


class DriveActions(ActionSpace):
    name = "drive"

    def __init__(self, env: Any) -> None:
        super().__init__(env)
        self.n = env.K

    def mask(self) -> np.ndarray:
        mask = np.zeros(self.n, dtype=bool)
        mask[: len(self.env.exits())] = True
        return mask

    def decode(self, action: int) -> Choice:
        n_exits = len(self.env.exits())
        if not n_exits:
            raise self.stranded()
        if 0 <= action < n_exits:
            return Choice(action, False, False)
        return Choice(min(max(action, 0), n_exits - 1), False, True)

    def encode(self, slot: int, scan: bool) -> int:
        return slot
