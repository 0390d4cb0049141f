"""``oracle-plan``: a look-ahead planner that knows the shift in advance — the yardstick.

The risk tour picks the next target by its score now. This planner knows every
hour's risk of the shift (and takes SUMO's travel times of the moment as the
travel times of the look-ahead: exact on empty roads, the recording's current
interval in ``replay``, a snapshot in ``micro``) and chooses among the tour's
``candidates`` best targets by *rollout* (Bertsekas' rollout algorithm): for each
candidate it simulates driving there and then following the risk tour itself
until ``horizon_s`` of simulated time has passed, scoring the edges entered with
the reward's own terms (coverage ρ_e(t_entry)·min(I_e, I_cap), the revisit
penalty, the time cost), and drives the cheapest path of the best one. Candidate
0 is the tour's own choice, so in its model the planner never does worse than
the tour over the horizon; what it gains is what looking ahead buys.

It is a reference, not a proof of optimality: learners are reported as a share
of it (docs/agents.md, "oracle-plan"). It neither scans nor dwells, and it does
not know the incidents of the shift (the reward's interception credit is luck
to it, as to every policy). Its compute time is the episode row's ``wall_s``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.tour import TargetTour
from patrol_sim.tour_search import (
    TOUR_BETA,
    TOUR_T0_S,
    Search,
    TourGraph,
    risk_reference,
    target_scores,
)


class OraclePlanPolicy(TargetTour):
    name = "oracle-plan"

    def __init__(
        self,
        candidates: int = 4,
        horizon_s: float = 600.0,
        beta: float = TOUR_BETA,
        t0_s: float = TOUR_T0_S,
    ) -> None:
        if candidates < 1 or horizon_s <= 0:
            msg = (
                f"oracle-plan needs candidates ≥ 1 and horizon_s > 0, not {candidates}, {horizon_s}"
            )
            raise ValueError(msg)
        self.candidates = candidates
        self.horizon_s = horizon_s
        self.beta = beta
        self.t0_s = t0_s
        self._path: list[int] = []

    def reset(self, env: Any) -> None:
        self._graph = TourGraph(
            env.road, beta=self.beta, risk_ref=risk_reference(env.edge_risk_shift_mean())
        )
        self._w = env.reward_weights
        self._path = []

    # ------------------------------------------------------------------ planning
    def _hour(self, t: float) -> int:
        return min(max(int((t - self._t0) // 3600), 0), len(self._risk) - 1)

    def _search(self, cur: int, t: float, last: np.ndarray) -> tuple[Search, np.ndarray]:
        h = self._hour(t)
        if h not in self._graphs:  # travel times are fixed over a plan: one graph an hour
            self._graphs[h] = self._graph.cost_graph(self._risk[h], self._tt)
        search = self._graph.search(cur, self._risk[h], self._tt, graph=self._graphs[h])
        score = target_scores(
            search, self._risk[h], t - last, idle_cap_s=self._w.idle_cap_s, t0_s=self.t0_s
        )
        return search, score

    def _plan(self, env: Any, cur: int) -> list[int]:
        t = env.sim_time()
        self._t0, self._risk = env.edge_risk_by_hour()
        self._tt = np.maximum(env.travel_times_now(), 0.1)
        self._graphs: dict[int, Any] = {}
        last = t - env.idleness_now()
        search, score = self._search(cur, t, last)
        order = np.argsort(-score, kind="stable")[: self.candidates]
        paths = [search.path(int(c)) for c in order if score[c] > 0]
        if len(paths) <= 1:
            return paths[0] if paths else []
        t_end = min(t + self.horizon_s, env.shift_end())
        values = [self._rollout(p, t, last.copy(), t_end) for p in paths]
        return paths[int(np.argmax(values))]  # ties: the earlier candidate (the tour's first)

    def _rollout(self, path: list[int], t: float, last: np.ndarray, t_end: float) -> float:
        """The reward the model books driving ``path`` and then touring until ``t_end``."""
        w = self._w
        value = 0.0
        while True:
            for e in path[1:]:
                if t >= t_end:
                    return value
                idle = t - last[e]
                risk = float(self._risk[self._hour(t), e])
                value += w.coverage * risk * min(idle, w.idle_cap_s) / 3600.0
                if idle < w.revisit_window_s:
                    value -= w.revisit * (1.0 - idle / w.revisit_window_s)
                last[e] = t
                t += self._tt[e]
                value -= w.time_per_h * self._tt[e] / 3600.0
            if t >= t_end:
                return value
            search, score = self._search(path[-1], t, last)
            target = int(np.argmax(score))
            if not score[target] > 0:
                return value
            path = search.path(target)
