"""The road graph the patrol sees: drivable edges, exits ordered by turning angle.

Read once from the SUMO net with sumolib. Action *slots* are the exits of the
coming junction sorted by clockwise turning angle (sharpest left first, then
straight, then right; a U-turn last), so slot numbers mean the same kind of
move in any city.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from patrol_io.vehicle import PATROL_VCLASS


def _heading(p: tuple[float, float], q: tuple[float, float]) -> float:
    return math.atan2(q[1] - p[1], q[0] - p[0])


def turn_angle_deg(
    in_shape: list[tuple[float, float]], out_shape: list[tuple[float, float]]
) -> float:
    """Clockwise turning angle from the end of one edge into the start of the next, in (-180, 180]."""
    h_in = _heading(in_shape[-2], in_shape[-1])
    h_out = _heading(out_shape[0], out_shape[1])
    d = math.degrees(h_in - h_out)  # clockwise positive
    d = (d + 180.0) % 360.0 - 180.0
    return 180.0 if d == -180.0 else d


@dataclass
class RoadNetwork:
    ids: list[str]  # drivable edge ids
    index: dict[str, int]
    length: np.ndarray  # [E] m
    speed: np.ndarray  # [E] m/s, lane speed limit
    from_node: np.ndarray  # [E] node index
    to_node: np.ndarray  # [E] node index
    node_ids: list[str]
    mid_xy: np.ndarray  # [E, 2] net coordinates
    shapes: list[np.ndarray]  # per edge polyline, net coordinates
    succ: list[list[int]]  # exits of each edge's end junction, ordered by turning angle
    succ_angle: list[list[float]]
    pred: list[list[int]]
    lanes: list[list[str]]
    net_path: Path
    _net: object | None = None  # sumolib net, for coordinate conversion

    @classmethod
    def load(cls, net_path: str | Path) -> RoadNetwork:
        import sumolib

        net = sumolib.net.readNet(str(net_path), withInternal=False)
        edges = [
            e for e in net.getEdges() if e.allows(PATROL_VCLASS) and e.getFunction() != "internal"
        ]
        edges.sort(key=lambda e: e.getID())
        ids = [e.getID() for e in edges]
        index = {k: i for i, k in enumerate(ids)}
        nodes = sorted(
            {e.getFromNode().getID() for e in edges} | {e.getToNode().getID() for e in edges}
        )
        nindex = {k: i for i, k in enumerate(nodes)}
        shapes = [np.asarray(e.getShape(), dtype=float) for e in edges]
        succ: list[list[int]] = []
        succ_angle: list[list[float]] = []
        pred: list[list[int]] = [[] for _ in edges]
        for i, e in enumerate(edges):
            outs = []
            for nxt in e.getAllowedOutgoing(PATROL_VCLASS):
                j = index.get(nxt.getID())
                if j is None or j == i:
                    continue
                outs.append((turn_angle_deg(e.getShape(), nxt.getShape()), j))
            outs.sort()
            succ.append([j for _, j in outs])
            succ_angle.append([a for a, _ in outs])
            for _, j in outs:
                pred[j].append(i)
        return cls(
            ids=ids,
            index=index,
            length=np.array([e.getLength() for e in edges]),
            speed=np.array([e.getSpeed() for e in edges]),
            from_node=np.array([nindex[e.getFromNode().getID()] for e in edges]),
            to_node=np.array([nindex[e.getToNode().getID()] for e in edges]),
            node_ids=nodes,
            mid_xy=np.array([_midpoint(s) for s in shapes]),
            shapes=shapes,
            succ=succ,
            succ_angle=succ_angle,
            pred=pred,
            lanes=[[ln.getID() for ln in e.getLanes()] for e in edges],
            net_path=Path(net_path),
            _net=net,
        )

    @property
    def n_edges(self) -> int:
        return len(self.ids)

    @property
    def max_exits(self) -> int:
        return max((len(s) for s in self.succ), default=0)

    def lonlat_to_xy(self, lon: np.ndarray, lat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # sumolib converts in place: pass copies
        x, y = self._net.convertLonLat2XY(  # type: ignore[attr-defined]
            np.array(lon, dtype=float), np.array(lat, dtype=float)
        )
        return np.asarray(x, dtype=float), np.asarray(y, dtype=float)

    def xy_to_lonlat(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lon, lat = self._net.convertXY2LonLat(  # type: ignore[attr-defined]
            np.array(x, dtype=float), np.array(y, dtype=float)
        )
        return np.asarray(lon, dtype=float), np.asarray(lat, dtype=float)


def _midpoint(shape: np.ndarray) -> np.ndarray:
    """Point halfway along a polyline."""
    seg = np.hypot(*np.diff(shape, axis=0).T)
    if seg.sum() == 0:
        return shape[0]
    half = seg.sum() / 2
    k = int(np.searchsorted(np.cumsum(seg), half))
    k = min(k, len(seg) - 1)
    before = np.cumsum(seg)[k] - seg[k]
    f = (half - before) / seg[k] if seg[k] > 0 else 0.0
    return shape[k] + f * (shape[k + 1] - shape[k])
