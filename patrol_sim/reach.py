"""What each exit leads to: the best unwatched risk per second of driving beyond it.

The ``local`` observation sees a block and a half ahead; the risk tour (agents/
baselines.py), which beats every learner on it, plans over the whole network. The
``reach`` observation gives a learner the risk tour's quantity per exit, so it can
learn what the tour cannot (when to dwell, scan, or give up a target for another):

    reach_k = max_v  ρ_v(t) · min(I_v, I_cap) / (τ_k + T_k(v) + t0)

over every edge v, with ρ this hour's risk, I the idleness, τ_k the exit's travel
time and T_k(v) the quickest travel time from the end of exit k to the end of v,
under SUMO's current travel times (:meth:`PatrolEnv.travel_times_now`). One
multi-source Dijkstra over the edge graph per decision (scipy), on a sparse graph
whose structure is built once: each decision writes only the arcs' weights.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

T0_S = 10.0  # the risk tour's t0: a target's value is spread over at least 10 s of driving


def successor_arcs(road: Any) -> tuple[np.ndarray, np.ndarray]:
    """(from edge, to edge) of every allowed turn: the edge graph's arcs."""
    rows = [i for i, outs in enumerate(road.succ) for _ in outs]
    cols = [j for outs in road.succ for j in outs]
    return np.asarray(rows, dtype=np.int64), np.asarray(cols, dtype=np.int64)


class ReachFeatures:
    """Per exit slot, ``reach_k`` in units of ``ref`` (risk scale × idleness cap per 10 min)."""

    def __init__(self, road: Any, *, risk_scale: float, idle_cap_s: float) -> None:
        rows, cols = successor_arcs(road)
        n = road.n_edges
        # CSR layout of the arcs once; ``_arc_head[k]`` is the edge whose travel time
        # weighs the k-th stored arc (an arc i -> j costs j's travel time)
        order = np.lexsort((cols, rows))
        rows, cols = rows[order], cols[order]
        if len(rows) and np.any((np.diff(rows) == 0) & (np.diff(cols) == 0)):
            msg = "the road graph lists a turn twice (road.succ has a repeated exit)"
            raise ValueError(msg)
        indptr = np.searchsorted(rows, np.arange(n + 1)).astype(np.int32)
        self._graph = sp.csr_matrix(
            (np.ones(len(cols)), cols.astype(np.int32), indptr), shape=(n, n)
        )
        self._arc_head = cols
        self._cap = idle_cap_s
        self._ref = risk_scale * idle_cap_s / 600.0

    def __call__(
        self, exits: list[int], travel_time: np.ndarray, risk: np.ndarray, idleness: np.ndarray
    ) -> np.ndarray:
        if not exits:
            return np.zeros(0, dtype=np.float32)
        tt = np.maximum(travel_time, 0.1)
        self._graph.data[:] = tt[self._arc_head]
        dist = dijkstra(self._graph, indices=exits)  # (exits, edges): end of exit k to end of v
        value = risk * np.minimum(idleness, self._cap)
        drive = tt[np.asarray(exits)][:, None] + dist + T0_S
        score = np.where(np.isfinite(drive), value[None, :] / drive, 0.0)
        return (score.max(axis=1) / self._ref).astype(np.float32)
