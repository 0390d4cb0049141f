"""Policies that need no learning: what any reviewer compares a learned patrol to.

- ``random``: a uniformly random valid action (a random walk).
- ``greedy``: the exit with the highest risk ahead (no memory).
- ``idleness``: the exit idle the longest (Machado et al. 2002's conscientious agent).
- ``fixed-loop``: a fixed closed tour through the highest-risk edges, driven
  over and over — today's static patrol route.
- ``oracle-plan`` (agents.oracle): the risk tour with a look-ahead over the whole
  shift's risk — not a heuristic a patrol could run, the yardstick learners are
  measured against.
- ``risk-tour``: drive the cheapest path to the edge with the most unwatched
  risk per unit of travel, under an edge cost that falls with risk, again and
  again (the strongest heuristic: the bar a learner must clear).

They use the environment's query methods (current edge, exits, risk now,
idleness), never SUMO directly, and never dwell or scan unless told to.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from agents.oracle import OraclePlanPolicy
from agents.tour import TargetTour
from patrol_sim.reach import successor_arcs
from patrol_sim.tour_search import TOUR_BETA, TOUR_IDLE_CAP_S, TOUR_T0_S, TargetRanking


class PatrolView(Protocol):
    """What a non-learning policy may ask the environment."""

    K: int
    road: Any
    sumo_seed: int  # the running episode's

    def action_masks(self) -> np.ndarray: ...
    def current_edge(self) -> int: ...
    def exits(self) -> list[int]: ...
    def edge_risk_now(self) -> np.ndarray: ...
    def edge_risk_shift_mean(self) -> np.ndarray: ...
    def idleness_now(self) -> np.ndarray: ...
    def travel_times_now(self) -> np.ndarray: ...
    # what only a planner that knows the shift in advance reads (agents.oracle)
    def edge_risk_by_hour(self) -> tuple[float, np.ndarray]: ...
    def sim_time(self) -> float: ...
    def shift_end(self) -> float: ...


class Policy(Protocol):
    name: str

    def reset(self, env: PatrolView) -> None: ...
    def act(self, obs: dict[str, np.ndarray], env: PatrolView) -> int: ...


class RandomPolicy:
    """A uniformly random valid action, drawn from a stream of (seed, the episode's seed).

    Re-seeded at each episode's reset, so an episode's walk is the same whichever
    episodes ran before it in this instance (a set of 1 or of 20, any worker).
    """

    name = "random"

    def __init__(self, seed: int = 0) -> None:
        self.seed = seed
        self.rng = np.random.default_rng(seed)

    def reset(self, env: PatrolView) -> None:
        self.rng = np.random.default_rng([self.seed, env.sumo_seed])

    def act(self, obs: dict[str, np.ndarray], env: PatrolView) -> int:
        valid = np.flatnonzero(np.asarray(obs["action_mask"], dtype=bool))
        return int(self.rng.choice(valid))


class GreedyRiskPolicy:
    """Exit with the highest edge risk this hour plus half the best risk one block beyond."""

    name = "greedy"

    def reset(self, env: PatrolView) -> None:
        pass

    def act(self, obs: dict[str, np.ndarray], env: PatrolView) -> int:
        risk = env.edge_risk_now()
        succ = env.road.succ
        scores = [risk[j] + 0.5 * (risk[succ[j]].max() if succ[j] else 0.0) for j in env.exits()]
        return 2 * int(np.argmax(scores))


class IdlenessPolicy:
    """Conscientious agent: the exit whose edge has waited longest (ties: higher risk)."""

    name = "idleness"

    def reset(self, env: PatrolView) -> None:
        pass

    def act(self, obs: dict[str, np.ndarray], env: PatrolView) -> int:
        idle = env.idleness_now()
        risk = env.edge_risk_now()
        exits = env.exits()
        key = [(idle[j], risk[j]) for j in exits]
        return 2 * max(range(len(exits)), key=lambda i: key[i])


class FixedLoopPolicy:
    """A closed tour through the top-risk edges (by mean risk over the shift), repeated."""

    name = "fixed-loop"

    def __init__(self, n_hotspots: int = 12) -> None:
        self.n_hotspots = n_hotspots
        self.loop: list[int] = []

    def reset(self, env: PatrolView) -> None:
        road = env.road
        rows, cols = successor_arcs(road)
        self._graph = sp.csr_matrix((road.length[cols], (rows, cols)), shape=(road.n_edges,) * 2)
        risk = env.edge_risk_shift_mean()
        targets = [int(e) for e in np.argsort(-risk, kind="stable")[: self.n_hotspots]]
        self.loop = self._tour(targets)
        self._k = 0  # position on the loop (edges may repeat on it)
        self._detour: list[int] = []

    def _path(self, src: int, dst: int) -> list[int]:
        _, pred = dijkstra(self._graph, indices=src, return_predecessors=True)
        if pred[dst] < 0 and src != dst:
            return []
        path = [dst]
        while path[-1] != src:
            path.append(int(pred[path[-1]]))
        return path[::-1]

    def _tour(self, targets: list[int]) -> list[int]:
        """Nearest-neighbour order of the targets, joined by shortest paths into a cycle."""
        if not targets:
            return []
        dist = dijkstra(self._graph, indices=targets)
        order = [targets[0]]
        left = set(targets[1:])
        while left:
            i = targets.index(order[-1])
            nxt = min(left, key=lambda t: (dist[i, t], t))
            order.append(nxt)
            left.remove(nxt)
        loop: list[int] = []
        for a, b in zip(order, [*order[1:], order[0]], strict=True):
            seg = self._path(a, b)
            loop += seg[:-1] if seg else [a]
        return loop

    def act(self, obs: dict[str, np.ndarray], env: PatrolView) -> int:
        cur = env.current_edge()
        exits = env.exits()
        n = len(self.loop)
        at = next((i % n for i in range(self._k, self._k + n) if self.loop[i % n] == cur), None)
        if at is not None:
            self._k = (at + 1) % n
            self._detour = []
            nxt = self.loop[self._k]
        else:  # off the loop (start, refuel, re-insertion): shortest way back onto it
            if not self._detour or self._detour[0] != cur:
                dist = dijkstra(self._graph, indices=cur)
                goal = min(range(n), key=lambda i: (dist[self.loop[i]], i))
                self._detour = self._path(cur, self.loop[goal])
                self._k = goal
            nxt = self._detour[1] if len(self._detour) > 1 else exits[0]
            self._detour = self._detour[1:]
        return 2 * exits.index(nxt) if nxt in exits else 0


class RiskTourPolicy(TargetTour):
    """Repeatedly drive the cheapest path to the best target under a risk-discounted cost.

    Edge cost (what entering edge e costs): c_e = τ_e(t) · exp(−β · ρ_e(t) / ρ_ref), τ_e
    SUMO's current travel time, ρ_e this hour's risk, ρ_ref the 99th percentile of the
    shift's positive risk (so β is unitless; β = 0 is the plain quickest path). The
    target is the edge with the most risk accumulated unwatched, ρ_e · min(I_e, I_cap)
    (the reward's coverage term), per second of driving along its cheapest path:
    argmax ρ_e·min(I_e, I_cap) / (T_e + t0). The patrol drives there, then picks the
    next target; on the way risky blocks are cheaper, so the path bends through them.
    β and t0 were swept once (docs/agents.md).
    """

    name = "risk-tour"

    def __init__(
        self, beta: float = TOUR_BETA, t0_s: float = TOUR_T0_S, idle_cap_s: float = TOUR_IDLE_CAP_S
    ) -> None:
        self.ranking = TargetRanking(beta, t0_s, idle_cap_s)
        self._path: list[int] = []

    def reset(self, env: PatrolView) -> None:
        self.ranking.reset(env)
        self._path = []

    def _plan(self, env: PatrolView, cur: int) -> list[int]:
        best = self.ranking.rank(env, cur, 1)
        return best.path(0) if len(best.targets) else []


POLICIES: dict[str, Callable[..., Policy]] = {
    "random": RandomPolicy,
    "greedy": GreedyRiskPolicy,
    "idleness": IdlenessPolicy,
    "fixed-loop": FixedLoopPolicy,
    "risk-tour": RiskTourPolicy,
    "oracle-plan": OraclePlanPolicy,
}


def make_policy(name: str, *, seed: int = 0) -> Policy:
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; choose from {sorted(POLICIES)}")
    return POLICIES[name](seed=seed) if name == "random" else POLICIES[name]()
