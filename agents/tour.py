"""The drive-to-target loop the risk tour and ``oracle-plan`` share.

The search itself (cost graph, cheapest paths, target scores, the ranking) is
``patrol_sim.tour_search``: the env's ``targets`` action space ranks targets
with it too, so its slot 0 is exactly the tour's choice.
"""

from __future__ import annotations

from typing import Any

import numpy as np


class TargetTour:
    """Drive a planned path to a target; plan again on arrival or when pushed off it.

    The risk tour and ``oracle-plan`` differ only in ``_plan`` (how the target is chosen).
    """

    _path: list[int]

    def _plan(self, env: Any, cur: int) -> list[int]:
        raise NotImplementedError

    def act(self, obs: dict[str, np.ndarray], env: Any) -> int:
        cur = env.current_edge()
        exits = env.exits()
        if len(self._path) < 2 or self._path[0] != cur:
            self._path = self._plan(env, cur)
        if len(self._path) < 2 or self._path[1] not in exits:
            self._path = []
            return 0  # nothing worth driving to (no risk anywhere): first exit
        self._path = self._path[1:]
        return 2 * exits.index(self._path[0])
