"""Profile plain SUMO on a built scenario: CPU time and traffic state per SUMO option.

No patrol, no TraCI: the scenario's ``.sumocfg`` run by the ``sumo`` binary from a
saved state at the start of a peak window (:func:`save_window_state`, one warm-up run
from an empty network), for a fixed window, once per variant (docs/networks.md,
"Profile"). Each run reports

- speed: SUMO's CPU seconds (user + system of the child process; the wall time of a
  shared machine is mostly waiting for a core) and wall seconds, both per simulated
  hour, and SUMO's vehicle updates per second (``--statistic-output``);
- traffic: at the window's end vehicles running / halted / waiting to insert
  (``--summary-output``), teleports and inserted vehicles in the window, mean speed of
  the running vehicles, and GEH of the counted edges' flows against the scenario's
  hourly targets (``counts.edgedata.xml``), both as hourly flows.

A variant is a set of extra SUMO options and, for signal variants, a rewritten copy
of the net (:func:`static_signals_net`).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import threading
import time
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from patrol_io.sumo_home import binary, sumo_env
from sumo_nets.demand import geh


@dataclass(frozen=True)
class Variant:
    """One profiled configuration: extra SUMO options (and a net rewrite) over the recipe."""

    name: str
    args: tuple[str, ...] = ()
    net: str | None = None  # "static-signals": the net's actuated programs run as fixed plans
    cold: bool = False  # starts from an empty network (the saved state does not fit it)
    # warms up its own state with its options (the base's state does not load under them)
    own_state: bool = False


# The options of issue 21, one at a time against the recipe ("base").
VARIANTS: tuple[Variant, ...] = (
    Variant("base"),
    Variant("reroute-300s", ("--device.rerouting.period", "300")),
    Variant("reroute-threads-2", ("--device.rerouting.threads", "2")),
    Variant("dijkstra", ("--routing-algorithm", "dijkstra")),
    Variant("astar", ("--routing-algorithm", "astar")),
    Variant("CH", ("--routing-algorithm", "CH")),
    Variant("CHWrapper", ("--routing-algorithm", "CHWrapper")),
    Variant("CCH", ("--routing-algorithm", "CCH")),
    # the same 180-s moving average of edge speeds, updated every 10 s instead of every
    # second; a state saved with 180 one-second steps aborts SUMO when loaded with 18
    Variant(
        "adapt-10s",
        (
            "--device.rerouting.adaptation-interval",
            "10",
            "--device.rerouting.adaptation-steps",
            "18",
        ),
        own_state=True,
    ),  # fmt: skip
    Variant("static-signals", net="static-signals"),
    Variant("detector-length-5", ("--tls.actuated.detector-length", "5")),
    Variant("jam-threshold-30", ("--tls.actuated.jam-threshold", "30")),
    Variant("step-2s", ("--step-length", "2")),
    Variant("action-step-2s", ("--default.action-step-length", "2")),
    # a state saved with internal lanes does not load without them
    Variant("no-internal-links", ("--no-internal-links", "true"), own_state=True),
    Variant("base-cold", cold=True),
    # the traffic's own spread: the same recipe under another seed, warmed up from empty
    Variant("seed-43", ("--seed", "43"), own_state=True),
    Variant("teleport-120s", ("--time-to-teleport", "120")),
)
VARIANT_BY_NAME = {v.name: v for v in VARIANTS}


def sumo_cmd(sumocfg: Path, *, begin: float, end: float, extra: Sequence[str] = ()) -> list[str]:
    return [binary("sumo"), "-c", str(sumocfg), "--begin", f"{begin:g}", "--end", f"{end:g}",
            "--no-step-log", "true", "--no-warnings", "true", *extra]  # fmt: skip


def save_window_state(
    sumocfg: Path, *, begin: float, warmup_s: float, out: Path, extra: Sequence[str] = ()
) -> Path:
    """Run from an empty network at ``begin`` for ``warmup_s`` and save SUMO's state there.

    dc-downtown at 0.5 of the counts is steady about 10 minutes after a cold start
    (docs/networks.md), so a 30-minute warm-up reaches the peak's traffic.
    """
    at = begin + warmup_s
    cmd = sumo_cmd(sumocfg, begin=begin, end=at + 1, extra=extra)
    cmd += ["--save-state.times", f"{at:g}", "--save-state.files", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, env=sumo_env())
    if done.returncode != 0 or not out.exists():
        msg = f"{sumocfg}: the warm-up run to {at:g} s failed: {done.stderr.strip()[-2000:]}"
        raise RuntimeError(msg)
    return out


def static_signals_net(net: Path, out: Path) -> Path:
    """A copy of ``net`` whose actuated signal programs are fixed plans (their phases' durations).

    netconvert writes an actuated phase's ``duration`` too (its initial length), which a
    static program runs; the actuation ``<param>``s are dropped.
    """
    text = net.read_text()
    text, n = re.subn(r'(<tlLogic [^>]*type=)"actuated"', r'\1"static"', text)
    if n == 0:
        msg = f"{net}: no actuated tlLogic to make static"
        raise ValueError(msg)
    text = re.sub(r'(<tlLogic [^>]*type="static"[^>]*>)(.*?)(</tlLogic>)',
                  lambda m: m[1] + re.sub(r"\s*<param [^>]*/>", "", m[2]) + m[3],
                  text, flags=re.S)  # fmt: skip
    out.write_text(text)
    return out


def _counts(path: Path) -> dict[int, dict[str, float]]:
    """Hour index -> edge id -> target vehicles entering (the build's counts.edgedata.xml)."""
    hours: dict[int, dict[str, float]] = {}
    for interval in ET.parse(path).getroot().iter("interval"):
        h = int(float(interval.get("begin", "0")) // 3600)
        hours[h] = {e.get("id", ""): float(e.get("entered", "0")) for e in interval.iter("edge")}
    return hours


def window_geh(edgedata: Path, counts: Path, *, begin: float, end: float) -> dict[str, float]:
    """GEH of each counted edge's flow in [begin, end) against its target, as hourly flows.

    Simulated flow = vehicles entering the edge plus vehicles departing on it
    (``edgeData`` entered + departed); the target is the hour's count (the window
    must lie within one hour). GEH is taken on hourly-equivalent flows (× 3600 / window).
    """
    h = int(begin // 3600)
    if end > (h + 1) * 3600:
        msg = f"GEH window [{begin:g}, {end:g}) spans an hour boundary: keep it within hour {h}"
        raise ValueError(msg)
    targets = _counts(counts).get(h, {})
    got: dict[str, float] = {}
    for e in ET.parse(edgedata).getroot().iter("edge"):
        got[e.get("id", "")] = float(e.get("entered", "0")) + float(e.get("departed", "0"))
    per_hour = 3600.0 / (end - begin)
    gehs = sorted(geh(got.get(k, 0.0) * per_hour, c) for k, c in targets.items())
    n = len(gehs)
    sim_total = sum(got.get(k, 0.0) for k in targets) * per_hour
    return {
        "geh_lt5_share": sum(g < 5 for g in gehs) / n if n else float("nan"),
        "geh_median": gehs[n // 2] if n else float("nan"),
        "counted_flow_share": sim_total / sum(targets.values()) if targets else float("nan"),
    }


def _last_summary_step(path: Path) -> dict[str, float]:
    last: dict[str, str] = {}
    for _, el in ET.iterparse(path):
        if el.tag == "step":
            last = dict(el.attrib)
            el.clear()
    return {k: float(v) for k, v in last.items()}


def _statistics(path: Path) -> dict[str, float]:
    root = ET.parse(path).getroot()
    veh = root.find("vehicles")
    tel = root.find("teleports")
    perf = root.find("performance")
    trips = root.find("vehicleTripStatistics")
    nan = float("nan")
    if veh is None or tel is None or perf is None:
        msg = f"{path}: not a SUMO --statistic-output file (vehicles/teleports/performance)"
        raise ValueError(msg)
    return {
        "inserted": float(veh.get("inserted", "0")),
        "teleports": float(tel.get("total", "0")),
        "ups": float(perf.get("vehicleUpdatesPerSecond", "nan")),
        "sumo_clock_s": float(perf.get("clockDuration", "nan")),  # SUMO's own, loading excluded
        # trips that ended in the window (--duration-log.statistics writes them)
        "trip_time_loss_s": float(trips.get("timeLoss", "nan")) if trips is not None else nan,
    }


def _run_measured(
    cmd: list[str], *, cwd: Path, log: Path, timeout_s: float | None = None
) -> tuple[float, float]:
    """Run ``cmd``; return (CPU seconds of that child alone, wall seconds).

    ``os.wait4`` gives the child's own resource usage, so runs in parallel threads
    are measured apart (``RUSAGE_CHILDREN`` would sum them). A run past ``timeout_s``
    of wall time is killed (a variant many times slower than base, such as CH).
    """
    with log.open("w") as out:
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=sumo_env(), cwd=cwd)
        timer = threading.Timer(timeout_s, proc.kill) if timeout_s else None
        if timer is not None:
            timer.start()
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        if timer is not None:
            timer.cancel()
    proc.returncode = os.waitstatus_to_exitcode(status)
    cpu = usage.ru_utime + usage.ru_stime
    if timeout_s and wall >= timeout_s and proc.returncode != 0:
        msg = f"{cmd[2]}: stopped after {wall:.0f} s wall, {cpu:.0f} CPU s (the timeout)"
        raise RuntimeError(msg)
    if proc.returncode != 0:
        msg = f"{cmd[2]}: SUMO failed (exit {proc.returncode}): {log.read_text()[-2000:]}"
        raise RuntimeError(msg)
    return cpu, wall


def run_window(
    scenario_dir: Path,
    variant: Variant,
    *,
    begin: float,
    window_s: float,
    state: Path | None,
    work: Path,
    tag: str = "",
    timeout_s: float | None = None,
) -> dict[str, Any]:
    """One measured SUMO run of ``variant`` over [begin, begin + window_s).

    A second run that stops after the first step measures loading (net, state, the
    route file read up to ``begin``); ``cpu_per_sim_h`` is the window's CPU without it.
    """
    sumocfg = next(scenario_dir.glob("*.sumocfg"))
    work.mkdir(parents=True, exist_ok=True)
    work, state = work.resolve(), state.resolve() if state is not None else None  # SUMO's cwd
    tag = tag or f"{variant.name}_{int(begin)}"
    end = begin + window_s
    edgedata = work / f"{tag}.edgedata.xml"
    add = work / f"{tag}.edgedata.add.xml"
    add.write_text(f'<additional>\n    <edgeData id="profile" begin="{begin:g}" end="{end:g}" '
                   f'file="{edgedata.resolve()}" excludeEmpty="true"/>\n</additional>\n')  # fmt: skip
    additional = ",".join([*_cfg_additional(sumocfg), str(add.resolve())])
    outputs = ["--additional-files", additional,
               "--summary-output", str(work / f"{tag}.summary.xml"),
               "--statistic-output", str(work / f"{tag}.stats.xml"),
               "--duration-log.statistics", "true"]  # fmt: skip
    extra = list(variant.args)
    if variant.net == "static-signals":
        net = work / f"{tag}.static-signals.net.xml"
        static_signals_net(next(scenario_dir.glob("*.net.xml")), net)
        extra += ["--net-file", str(net)]
    if state is not None and not variant.cold:
        extra += ["--load-state", str(state)]
    cmd = sumo_cmd(sumocfg, begin=begin, end=end, extra=[*outputs, *extra])
    cpu, wall = _run_measured(cmd, cwd=scenario_dir, log=work / f"{tag}.log", timeout_s=timeout_s)
    load_cmd = sumo_cmd(sumocfg, begin=begin, end=begin + 1, extra=extra)
    load_cpu, load_wall = _run_measured(load_cmd, cwd=scenario_dir, log=work / f"{tag}.load.log")
    last = _last_summary_step(work / f"{tag}.summary.xml")
    per_hour = 3600.0 / window_s
    row: dict[str, Any] = {
        "variant": variant.name,
        "begin": begin,
        "window_s": window_s,
        "cold": state is None or variant.cold,
        "cpu_s": cpu,
        "load_cpu_s": load_cpu,
        "wall_s": wall,
        "cpu_per_sim_h": max(cpu - load_cpu, 0.0) * per_hour,
        "wall_per_sim_h": max(wall - load_wall, 0.0) * per_hour,
        "running": last.get("running", 0.0),
        "halting": last.get("halting", 0.0),
        "waiting": last.get("waiting", 0.0),
        "mean_speed": last.get("meanSpeed", 0.0),
        **_statistics(work / f"{tag}.stats.xml"),
    }
    counts = scenario_dir / "counts.edgedata.xml"  # only a count-calibrated build has one
    nan = float("nan")
    row |= (window_geh(edgedata, counts, begin=begin, end=end) if counts.exists() else
            {"geh_lt5_share": nan, "geh_median": nan, "counted_flow_share": nan})  # fmt: skip
    return row


def _cfg_additional(sumocfg: Path) -> list[str]:
    el = ET.parse(sumocfg).getroot().find("input/additional-files")
    files = (el.get("value", "") if el is not None else "").split(",")
    return [str((sumocfg.parent / f).resolve()) for f in files if f]


def load_average() -> float:
    return float(Path("/proc/loadavg").read_text().split()[0])


def run_order(variants: Sequence[Variant], *, ref_every: int = 1) -> list[Variant]:
    """The runs of one window: a reference run, then ``ref_every`` variants, a reference …

    The reference is ``base`` (from the saved state), or ``base-cold`` for a variant
    that starts from an empty network; ``ref_every=1`` gives A B A C A …
    """
    refs = {False: VARIANT_BY_NAME["base"], True: VARIANT_BY_NAME["base-cold"]}
    order: list[Variant] = []
    since = 0
    for v in variants:
        if v in refs.values():
            continue
        ref = refs[v.cold]
        if not order or order[-1].cold != v.cold:
            if order and order[-1] not in refs.values():
                order.append(refs[order[-1].cold])
            order.append(ref)
            since = 0
        order.append(v)
        since += 1
        if since == ref_every:
            order.append(ref)
            since = 0
    if order and order[-1] not in refs.values():
        order.append(refs[order[-1].cold])
    return order or [refs[False]]


def profile(
    scenario_dir: Path,
    variants: Sequence[Variant],
    *,
    windows: Sequence[tuple[float, Path | None]],
    window_s: float,
    work: Path,
    workers: int = 1,
    ref_every: int = 1,
    warmup_s: float = 1800.0,
    timeout_s: float | None = None,
) -> list[dict[str, Any]]:
    """Each variant once per window, interleaved with reference runs (:func:`run_order`).

    ``windows``: (begin, saved state at begin). The reference runs show what the
    machine's load does to the figures; each row has the load average at its start.
    A variant with ``own_state`` first warms up its own state under its options, for
    ``warmup_s`` up to ``begin`` as the window's state was (kept in ``work`` for the
    next profile). ``workers`` runs that many SUMO processes at once (CPU time is
    measured per process; wall time then includes their contention). Rows are appended
    to ``work/rows.jsonl`` as they finish, so an interrupted profile keeps its runs.
    """
    order = run_order(variants, ref_every=ref_every)
    jobs = [(i, v, begin, state) for begin, state in windows for i, v in enumerate(order)]
    work.mkdir(parents=True, exist_ok=True)
    log = work / "rows.jsonl"

    def one(job: tuple[int, Variant, float, Path | None]) -> dict[str, Any]:
        i, v, begin, state = job
        try:
            if v.own_state and state is not None:
                state = work / f"state_{int(begin)}_{v.name}.xml.gz"
                if not state.exists():
                    save_window_state(next(scenario_dir.glob("*.sumocfg")), begin=begin - warmup_s,
                                      warmup_s=warmup_s, out=state, extra=v.args)  # fmt: skip
            load = load_average()
            row = run_window(scenario_dir, v, begin=begin, window_s=window_s, state=state,
                             work=work, tag=f"{i:02d}_{v.name}_{int(begin)}",
                             timeout_s=timeout_s)  # fmt: skip
        except RuntimeError as exc:  # a variant SUMO refuses or crashes on: a row that says so
            load = load_average()
            row = {"variant": v.name, "begin": begin, "error": str(exc)[-500:]}
        row = {"seq": i, "load": load, **row}
        with log.open("a") as fd:
            fd.write(json.dumps(row) + "\n")
        return row

    with ThreadPoolExecutor(max_workers=workers) as pool:  # each job is one SUMO process
        return list(pool.map(one, jobs))


COLUMNS = (
    ("variant", "{}"), ("seq", "{}"), ("begin", "{:.0f}"), ("load", "{:.1f}"), ("cpu_per_sim_h", "{:.0f}"),
    ("wall_per_sim_h", "{:.0f}"), ("ups", "{:.0f}"), ("running", "{:.0f}"),
    ("halting", "{:.0f}"), ("waiting", "{:.0f}"), ("teleports", "{:.0f}"),
    ("inserted", "{:.0f}"), ("mean_speed", "{:.2f}"), ("geh_lt5_share", "{:.2f}"),
    ("geh_median", "{:.2f}"), ("counted_flow_share", "{:.2f}"),
)  # fmt: skip


def markdown_table(rows: Sequence[dict[str, Any]]) -> str:
    head = "| " + " | ".join(c for c, _ in COLUMNS) + " |"
    sep = "|" + "---|" * len(COLUMNS)
    nan = float("nan")  # a failed run has only its variant, window and error
    body = ["| " + " | ".join(f.format(r.get(c, nan)) for c, f in COLUMNS) + " |" for r in rows]
    return "\n".join([head, sep, *body]) + "\n"
