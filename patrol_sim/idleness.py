"""Idleness of edges (Machado et al. 2002): time since the patrol last passed.

Average idleness of an edge over a shift is the time-mean of its
instantaneous idleness; worst idleness is its longest gap. Both start counting
at the shift start (an unvisited edge is idle for the whole shift).
"""

from __future__ import annotations

import numpy as np


class IdlenessTracker:
    def __init__(self, n_edges: int, t0: float) -> None:
        self.t0 = t0
        self.last = np.full(n_edges, t0, dtype=float)
        self.sum_sq = np.zeros(n_edges)  # Σ gap² / 2 over closed gaps
        self.worst = np.zeros(n_edges)

    def idle(self, edge: int, t: float) -> float:
        return t - self.last[edge]

    def visit(self, edge: int, t: float) -> float:
        """Record a visit; return the idleness the edge had just before it."""
        gap = t - self.last[edge]
        self.sum_sq[edge] += gap * gap / 2
        if gap > self.worst[edge]:
            self.worst[edge] = gap
        self.last[edge] = t
        return gap

    def summary(self, edges: np.ndarray, t_end: float) -> tuple[float, float]:
        """(average idleness, worst idleness) in seconds over the given edges up to t_end."""
        if len(edges) == 0 or t_end <= self.t0:
            return 0.0, 0.0
        open_gap = t_end - self.last[edges]
        total = self.sum_sq[edges] + open_gap**2 / 2
        avg = float(np.mean(total / (t_end - self.t0)))
        worst = float(np.max(np.maximum(self.worst[edges], open_gap)))
        return avg, worst
