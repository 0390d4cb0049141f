"""The risk tour's search: a risk-discounted cost graph, cheapest paths, ranked targets.

One home for what the risk tour (``agents.baselines.RiskTourPolicy``), the
look-ahead planner (``agents.oracle.OraclePlanPolicy``) and the ``targets``
action space (``patrol_sim.actions.targets``) compute, so the planner's
candidate 0 and the action space's slot 0 are exactly the tour's choice.

Edge cost (what entering edge e costs): c_e = τ_e · exp(−β · ρ_e / ρ_ref); a
target's score is the risk accumulated unwatched on it per second of driving
there along its cheapest path: ρ_e · min(I_e, I_cap) / (T_e + t0).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from patrol_sim.reach import successor_arcs

# the risk tour's parameters (β and t0 swept once: docs/agents.md)
TOUR_BETA = 0.5
TOUR_T0_S = 10.0
TOUR_IDLE_CAP_S = 7200.0


@dataclass
class Search:
    """Cheapest paths from one edge: predecessors and the travel time along each path."""

    source: int
    pred: np.ndarray
    drive_s: np.ndarray  # travel time (s) along the cheapest path; inf where unreachable

    def path(self, target: int) -> list[int]:
        """Edges from the source to ``target``, both included."""
        path = [target]
        while path[-1] != self.source:
            path.append(int(self.pred[path[-1]]))
        return path[::-1]


class TourGraph:
    """The road's edge graph, searched under the tour's risk-discounted cost."""

    def __init__(self, road: Any, *, beta: float, risk_ref: float) -> None:
        self._rows, self._cols = successor_arcs(road)
        self.n = road.n_edges
        self.beta = beta
        self.risk_ref = risk_ref

    def cost_graph(self, risk: np.ndarray, tt: np.ndarray) -> sp.csr_matrix:
        cost = tt * np.exp(-self.beta * risk / self.risk_ref)
        return sp.csr_matrix((cost[self._cols], (self._rows, self._cols)), shape=(self.n, self.n))

    def search(
        self, source: int, risk: np.ndarray, tt: np.ndarray, graph: sp.csr_matrix | None = None
    ) -> Search:
        """Cheapest paths from ``source``; ``graph``: this ``cost_graph(risk, tt)`` if built."""
        if graph is None:
            graph = self.cost_graph(risk, tt)
        _, pred = dijkstra(graph, indices=source, return_predecessors=True)
        # travel time along each cheapest path: the same search on the tree of those
        # paths, weighted by τ (drive[v] = drive[pred[v]] + τ_v, added in path order)
        child = np.flatnonzero(pred >= 0)
        child = child[np.argsort(pred[child], kind="stable")]  # CSR rows: by parent
        indptr = np.searchsorted(pred[child], np.arange(self.n + 1))
        tree = sp.csr_matrix((tt[child], child, indptr), shape=(self.n, self.n))
        drive = dijkstra(tree, indices=source)
        return Search(source, pred, drive)


def risk_reference(shift_mean_risk: np.ndarray) -> float:
    """ρ_ref: the 99th percentile of the shift's positive risk (so β is unitless)."""
    pos = shift_mean_risk[shift_mean_risk > 0]
    return float(np.quantile(pos, 0.99)) if pos.size else 1.0


def target_scores(
    search: Search, risk: np.ndarray, idle_s: np.ndarray, *, idle_cap_s: float, t0_s: float
) -> np.ndarray:
    """ρ_e · min(I_e, I_cap) / (T_e + t0) per edge; −inf at the source and where unreachable."""
    value = risk * np.minimum(idle_s, idle_cap_s)
    drive = search.drive_s
    score = np.where(np.isfinite(drive), value / (drive + t0_s), -np.inf)
    score[search.source] = -np.inf
    return score


@dataclass
class RankedTargets:
    """The best targets from the current edge, best first (only those worth driving to)."""

    search: Search
    score: np.ndarray  # every edge's score
    targets: np.ndarray  # edge indices, score > 0, by falling score (ties: lower index first)

    def path(self, rank: int) -> list[int]:
        return self.search.path(int(self.targets[rank]))


class TargetRanking:
    """The risk tour's ranking of targets, from what a policy may ask the env."""

    def __init__(
        self,
        beta: float = TOUR_BETA,
        t0_s: float = TOUR_T0_S,
        idle_cap_s: float = TOUR_IDLE_CAP_S,
    ) -> None:
        self.beta = beta
        self.t0_s = t0_s
        self.idle_cap_s = idle_cap_s

    def reset(self, env: Any) -> None:
        """A new shift: ρ_ref from its mean risk."""
        ref = risk_reference(env.edge_risk_shift_mean())
        self.graph = TourGraph(env.road, beta=self.beta, risk_ref=ref)

    def rank(self, env: Any, cur: int, k: int) -> RankedTargets:
        """The ``k`` best targets from edge ``cur`` now (rank 0: the tour's argmax)."""
        risk = env.edge_risk_now()
        search = self.graph.search(cur, risk, np.maximum(env.travel_times_now(), 0.1))
        score = target_scores(
            search, risk, env.idleness_now(), idle_cap_s=self.idle_cap_s, t0_s=self.t0_s
        )
        best = np.argsort(-score, kind="stable")[:k]  # rank 0: np.argmax's (the first maximum)
        return RankedTargets(search, score, best[score[best] > 0])
