"""``targets``: ``Discrete(K)`` — drive to one of the K best targets of the risk tour's ranking.

A macro-action (a semi-MDP step): the agent picks a target, ranked by the
risk tour's own score (:class:`patrol_sim.tour_search.TargetRanking`; slot 0
is the tour's choice), and the patrol drives its cheapest path through every
junction on the way without asking; the step ends where the path ends, or
earlier where the patrol is pushed off it (a refuelling trip, a teleport). Its
``elapsed_s`` is the whole drive, so semi-MDP discounting (γ^(Δt/τ)) covers it.
Slot 0 always drives every step the risk tour would: the same path, replanned
at the same junctions. No scan, no dwell.

With no target worth driving to (no risk anywhere), slot 0 takes the first exit,
as the tour does. The action space adds per slot what the target is to the
observation (:meth:`TargetActions.features`): its unwatched risk and its score
over the network's risk scale (``target_scale: network``), or over the decision's
best target's (``decision``), so that a city of concentrated risk (Seattle's best
targets reach 3–4× the synthetic city's largest values on the network scale) shows a
learner the same range as the city it trained on.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from patrol_sim.actions.base import ActionSpace, Choice
from patrol_sim.tour_search import RankedTargets, TargetRanking

N_TARGET_FEATURES = 4
TARGET_SCALES = ("network", "decision")


class TargetActions(ActionSpace):
    name = "targets"

    def __init__(self, env: Any) -> None:
        super().__init__(env)
        self.n = env.K
        self.feature_dim = N_TARGET_FEATURES * self.n
        self.ranking = TargetRanking()
        self._value_ref = env.risk_scale * self.ranking.idle_cap_s  # ρ·min(I, I_cap) at its cap
        self.scale = env.cfg.target_scale
        if self.scale not in TARGET_SCALES:
            msg = f"target_scale must be one of {list(TARGET_SCALES)}, not {self.scale!r}"
            raise ValueError(msg)
        self._ranked: RankedTargets | None = None
        self._path: list[int] = []  # the path being driven, from the current edge on
        self._chosen = 0

    def reset(self) -> None:
        self.ranking.reset(self.env)
        self._path = []

    def at_decision(self) -> None:
        self._ranked = self.ranking.rank(self.env, self.env.current_edge(), self.n)

    def mask(self) -> np.ndarray:
        assert self._ranked is not None
        mask = np.zeros(self.n, dtype=bool)
        mask[: max(len(self._ranked.targets), 1)] = True  # none: slot 0, the first exit
        return mask

    def decode(self, action: int) -> Choice:
        assert self._ranked is not None
        if not self.env.exits():
            raise self.stranded()
        n_targets = len(self._ranked.targets)
        invalid = not 0 <= action < max(n_targets, 1)
        self._chosen = min(max(action, 0), max(n_targets, 1) - 1)
        if n_targets == 0:
            self._path = []
            return Choice(0, False, invalid)
        path = self._ranked.path(self._chosen)
        self._path = path[1:]
        return Choice(self.env.exits().index(path[1]), False, invalid)

    def encode(self, slot: int, scan: bool) -> int:
        return self._chosen

    def follow(self) -> int | None:
        """Drive on along the path while the patrol is where the path says (the tour's rule)."""
        path, exits = self._path, self.env.exits()
        if len(path) >= 2 and path[0] == self.env.current_edge() and path[1] in exits:
            self._path = path[1:]
            return exits.index(path[1])
        self._path = []
        return None

    def features(self) -> np.ndarray:
        """Per slot: valid, the target's unwatched risk, the drive there (÷ 10 min, ≤ 5), its
        score; risk and score ÷ the network's scale, or ÷ the decision's largest (in [0, 1])."""
        assert self._ranked is not None
        ranked, env = self._ranked, self.env
        out = np.zeros((self.n, N_TARGET_FEATURES), dtype=np.float32)
        e = ranked.targets
        if len(e):
            risk = env.edge_risk_now()[e]
            value = risk * np.minimum(env.idleness_now()[e], self.ranking.idle_cap_s)
            drive = ranked.search.drive_s[e]
            score = ranked.score[e] * 600.0
            if self.scale == "network":
                value, score = value / self._value_ref, score / self._value_ref
            else:
                value, score = value / max(value.max(), 1e-12), score / max(score.max(), 1e-12)
            out[: len(e), 0] = 1.0
            out[: len(e), 1] = value
            out[: len(e), 2] = np.minimum(drive / 600.0, 5.0)
            out[: len(e), 3] = score
        return out.reshape(-1)
