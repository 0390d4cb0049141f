"""Keep the largest strongly connected part of a SUMO net, so a patrol can't be trapped.

A vehicle that enters an edge from which some other edge cannot be reached
would be stuck (or teleported) forever; pruning to the largest strongly
connected component (SCC) of the edge graph, for the vehicle class that
drives it, removes such dead ends. The report says what was removed.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from patrol_io.sumo_home import binary, run_tool

# Refuse a network whose largest SCC holds less than this share of its edges:
# the rest of it would be unreachable or a trap, so the source data is broken.
MIN_SCC_SHARE = 0.5


class NetworkConnectivityError(ValueError):
    """The largest strongly connected part is too small a share of the network."""


@dataclass
class SccReport:
    """Connectivity of a net before pruning and what pruning removed."""

    edges_before: int
    edges_in_largest_scc: int
    components: int
    km_before: float
    km_kept: float
    removed_edges: list[str] = field(default_factory=list)

    @property
    def share(self) -> float:
        return self.edges_in_largest_scc / self.edges_before if self.edges_before else 0.0

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["share"] = round(self.share, 4)
        d["removed_count"] = len(self.removed_edges)
        d["removed_km"] = round(self.km_before - self.km_kept, 3)
        d["removed_edges"] = sorted(self.removed_edges)[:50]  # a sample; the count is above
        return d


def _read_net(net_file: Path) -> Any:
    import sumolib

    return sumolib.net.readNet(str(net_file), withInternal=False)


def largest_scc(net_file: str | Path, *, vclass: str = "passenger") -> tuple[set[str], SccReport]:
    """Edge ids of the largest SCC of the edge graph for ``vclass``; and the report."""
    net = _read_net(Path(net_file))
    edges = [e for e in net.getEdges() if e.getFunction() != "internal" and e.allows(vclass)]
    index = {e.getID(): i for i, e in enumerate(edges)}
    rows: list[int] = []
    cols: list[int] = []
    for e in edges:
        for to_edge, conns in e.getOutgoing().items():
            j = index.get(to_edge.getID())
            if j is None:
                continue
            if any(c.getFromLane().allows(vclass) and c.getToLane().allows(vclass) for c in conns):
                rows.append(index[e.getID()])
                cols.append(j)
    n = len(edges)
    if n == 0:
        report = SccReport(0, 0, 0, 0.0, 0.0)
        return set(), report
    graph = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    ncomp, labels = connected_components(graph, directed=True, connection="strong")
    sizes = np.bincount(labels)
    # Ties broken by the lowest label, which follows edge order: deterministic.
    best = int(np.argmax(sizes))
    keep = {edges[i].getID() for i in range(n) if labels[i] == best}
    lengths = {e.getID(): e.getLength() for e in edges}
    km_before = sum(lengths.values()) / 1000.0
    km_kept = sum(lengths[k] for k in keep) / 1000.0
    removed = [e.getID() for e in edges if e.getID() not in keep]
    report = SccReport(n, len(keep), int(ncomp), round(km_before, 3), round(km_kept, 3), removed)
    return keep, report


def prune_to_largest_scc(
    net_file: str | Path,
    *,
    vclass: str = "passenger",
    min_share: float = MIN_SCC_SHARE,
    what: str = "network",
) -> SccReport:
    """Rewrite ``net_file`` in place keeping only its largest SCC; return what was removed.

    Raises :class:`NetworkConnectivityError` when the largest SCC holds less
    than ``min_share`` of the edges (a broken source, not something to hide).
    """
    net_file = Path(net_file)
    keep, report = largest_scc(net_file, vclass=vclass)
    if report.edges_before == 0:
        msg = (
            f"{what}: {net_file} has no edges that vClass {vclass} may use: check the input "
            "covers roads (bbox, road classes) before building"
        )
        raise NetworkConnectivityError(msg)
    if report.share < min_share:
        msg = (
            f"{what}: {net_file}: the largest strongly connected part holds only "
            f"{report.edges_in_largest_scc} of {report.edges_before} edges "
            f"({report.share:.0%} < {min_share:.0%}); the network falls apart into "
            f"{report.components} pieces. Check one-way directions and that the bbox does "
            "not cut the road network into islands, or lower min_scc_share in the recipe"
        )
        raise NetworkConnectivityError(msg)
    if report.removed_edges:
        keep_file = net_file.with_suffix(".keep.txt")
        keep_file.write_text("\n".join(sorted(keep)) + "\n")
        tmp = net_file.with_name(net_file.name + ".tmp.xml")
        run_tool(
            [
                binary("netconvert"),
                "--sumo-net-file",
                str(net_file),
                "--keep-edges.input-file",
                str(keep_file),
                "--output-file",
                str(tmp),
                "--no-warnings",
            ],
            what=f"netconvert (keeping the largest SCC of {net_file.name})",
        )
        tmp.replace(net_file)
        keep_file.unlink()
    return report
