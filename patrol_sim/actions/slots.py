"""``slots``: ``Discrete(2·(K+1))`` — an exit of the coming junction or a dwell, with or
without scanning.

``a // 2`` is the slot (the K exits sorted by clockwise turning angle, then the
dwell slot K), ``a % 2`` the scan flag. An invalid action is mapped to the
nearest valid slot and counted.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from patrol_sim.actions.base import ActionSpace, Choice


class SlotActions(ActionSpace):
    name = "slots"

    def __init__(self, env: Any) -> None:
        super().__init__(env)
        self.K = env.K
        self.n = 2 * (self.K + 1)

    def mask(self) -> np.ndarray:
        n_exits = len(self.env.exits())
        mask = np.zeros(self.n, dtype=bool)
        mask[: 2 * n_exits] = True
        mask[2 * self.K : 2 * self.K + 2] = True  # dwell
        return mask

    def decode(self, action: int) -> Choice:
        slot, scan = divmod(action, 2) if 0 <= action < self.n else (-1, 0)
        n_exits = len(self.env.exits())
        invalid = not (0 <= slot < n_exits or slot == self.K)
        if invalid:
            slot = min(max(slot, 0), n_exits - 1) if n_exits else self.K
            scan = int(scan) & 1
        return Choice(slot, bool(scan), invalid)

    def encode(self, slot: int, scan: bool) -> int:
        return 2 * slot + int(scan)
