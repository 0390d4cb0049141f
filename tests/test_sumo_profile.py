"""The SUMO profile (sumo_nets/sumo_profile.py) and the recipe options it justifies.

Options kept in the recipe must not change the traffic: a rerouting-thread count is
checked to give the same routes as one thread on a short synthetic run with every
vehicle rerouting (docs/networks.md, "Profile").
"""

from __future__ import annotations

import math
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from patrol_io.sumo_home import sumo_env
from sumo_nets.demand import geh
from sumo_nets.sumo_profile import (
    VARIANT_BY_NAME,
    Variant,
    profile,
    run_window,
    save_window_state,
    static_signals_net,
    sumo_cmd,
    window_geh,
)

NET_WITH_ACTUATED = """<net>
    <tlLogic id="J1" type="actuated" programID="0" offset="0">
        <param key="max-gap" value="3.0"/>
        <phase duration="32" state="GGrr" minDur="5" maxDur="50"/>
        <phase duration="3"  state="yyrr"/>
    </tlLogic>
    <tlLogic id="J2" type="static" programID="0" offset="0">
        <phase duration="30" state="Gr"/>
    </tlLogic>
    <edge id="e"><param key="max-gap" value="keep"/></edge>
</net>
"""


def test_static_signals_net_makes_actuated_programs_fixed(tmp_path: Path) -> None:
    net = tmp_path / "a.net.xml"
    net.write_text(NET_WITH_ACTUATED)
    text = static_signals_net(net, tmp_path / "s.net.xml").read_text()
    assert 'type="actuated"' not in text
    assert text.count('type="static"') == 2
    assert 'duration="32"' in text  # the phase keeps its length: the fixed plan runs it
    assert '<param key="max-gap" value="3.0"/>' not in text  # actuation settings dropped
    assert '<param key="max-gap" value="keep"/>' in text  # other elements' params kept
    plain = tmp_path / "p.net.xml"
    plain.write_text(NET_WITH_ACTUATED.replace('"actuated"', '"static"'))
    with pytest.raises(ValueError, match="no actuated tlLogic"):
        static_signals_net(plain, tmp_path / "x.net.xml")


def test_window_geh_by_hand(tmp_path: Path) -> None:
    counts = tmp_path / "counts.edgedata.xml"
    counts.write_text(
        '<data>\n<interval id="h7" begin="25200" end="28800">\n'
        '<edge id="a" entered="400"/><edge id="b" entered="100"/><edge id="c" entered="40"/>\n'
        "</interval>\n</data>\n"
    )
    sim = tmp_path / "sim.edgedata.xml"  # a 15-minute window: flows x 4 per hour
    sim.write_text(
        '<meandata><interval begin="27000" end="27900">\n'
        '<edge id="a" entered="90" departed="10"/><edge id="b" entered="50"/>\n'
        '<edge id="x" entered="999"/>\n'  # not counted: ignored
        "</interval></meandata>\n"
    )
    got = window_geh(sim, counts, begin=27000, end=27900)
    gehs = sorted([geh(400, 400), geh(200, 100), geh(0, 40)])  # 0, 8.16, 8.94
    assert got["geh_median"] == pytest.approx(gehs[1])
    assert got["geh_lt5_share"] == pytest.approx(1 / 3)
    assert got["counted_flow_share"] == pytest.approx((400 + 200) / 540)
    with pytest.raises(ValueError, match="hour boundary"):
        window_geh(sim, counts, begin=27000, end=29000)
    assert not math.isnan(got["geh_median"])


def _routes(scenario: Path, out: Path, *extra: str) -> str:
    """vehroute output of 20 minutes from 07:00 with every vehicle rerouting every 60 s."""
    cmd = sumo_cmd(scenario / "synthetic.sumocfg", begin=25200, end=26400, extra=[
        "--device.rerouting.probability", "1", "--device.rerouting.period", "60",
        "--vehroute-output", str(out), "--vehroute-output.exit-times", "true", *extra])  # fmt: skip
    subprocess.run(cmd, check=True, capture_output=True, env=sumo_env())
    lines = out.read_text().splitlines()
    return "\n".join(ln for ln in lines if "<!--" not in ln and "generated on" not in ln)


@pytest.mark.slow
def test_rerouting_threads_change_no_route(synthetic_build: Path, tmp_path: Path) -> None:
    ref = _routes(synthetic_build, tmp_path / "ref.xml")
    assert ref.count("replacedAtTime") > 20  # vehicles took another path when rerouted
    two = _routes(synthetic_build, tmp_path / "t2.xml", "--device.rerouting.threads", "2")
    # the vehroute header lists the options; compare the vehicles only
    assert two[two.index("<vehicle ") :] == ref[ref.index("<vehicle ") :]
    # the check can fail: A* breaks ties between equal-cost paths of the grid otherwise
    astar = _routes(synthetic_build, tmp_path / "a.xml", "--routing-algorithm", "astar")
    assert astar[astar.index("<vehicle ") :] != ref[ref.index("<vehicle ") :]


@pytest.mark.slow
def test_profile_interleaves_references_and_measures_each_run(
    synthetic_build: Path, tmp_path: Path
) -> None:
    cfg = synthetic_build / "synthetic.sumocfg"
    state = save_window_state(cfg, begin=25200, warmup_s=120, out=tmp_path / "s.xml.gz")
    cold_nil = Variant("no-internal-links-cold", ("--no-internal-links", "true"), cold=True)
    variants = [*(VARIANT_BY_NAME[n] for n in ("base", "teleport-120s", "step-2s")), cold_nil]
    rows = profile(synthetic_build, variants, windows=[(25320, state)], window_s=120,
                   work=tmp_path / "runs", workers=2)  # fmt: skip
    names = [r["variant"] for r in rows]
    assert names == ["base", "teleport-120s", "base", "step-2s", "base",
                     "base-cold", "no-internal-links-cold", "base-cold"]  # fmt: skip
    by = {r["variant"]: r for r in rows}
    warm, cold = by["base"], by["base-cold"]
    assert warm["running"] > cold["running"] > 0  # the state carries the warm network
    # each run's own CPU time and its loading's (a 2-minute synthetic window costs
    # about as much as loading, so the two are not compared here)
    assert all(r["cpu_s"] > 0 and r["load_cpu_s"] > 0 and r["cpu_per_sim_h"] >= 0 for r in rows)
    assert all(r["ups"] > 0 for r in rows)
    # the same state and seed give the same traffic: a variant's difference is its own
    same = ("running", "halting", "waiting", "inserted", "teleports", "mean_speed")
    bases = [r for r in rows if r["variant"] == "base"]
    assert all(r[k] == bases[0][k] for r in bases for k in same)
    # a 2-s step changes the traffic (the reason it is not in the recipe)
    assert by["step-2s"]["mean_speed"] != warm["mean_speed"]


def test_recipe_routing_options_reach_the_sumocfg() -> None:
    import datetime as dt

    from sumo_nets.assemble import _sim_options
    from sumo_nets.common import ScenarioSpec, sumocfg_xml

    sim = _sim_options({"rerouting_period_s": 120, "routing": {"routing-algorithm": "astar"}})
    spec = ScenarioSpec(name="x", city="dc", timezone="UTC", net_file="x.net.xml",
                        route_files=["x.rou.xml"], start_edges=[], stations=[],
                        date_window=(dt.date(2024, 1, 1), dt.date(2024, 1, 2)), sim=sim)  # fmt: skip
    root = ET.fromstring(sumocfg_xml(spec))
    assert root.find("routing/routing-algorithm").get("value") == "astar"
    assert root.find("routing/device.rerouting.period").get("value") == "120.0"
    plain = ScenarioSpec(**{**spec.__dict__, "sim": _sim_options({})})
    assert ET.fromstring(sumocfg_xml(plain)).find("routing") is None
    with pytest.raises(ValueError, match="unknown SUMO routing options"):
        _sim_options({"routing": {"routing-algorithim": "astar"}})  # a typo is refused


@pytest.mark.slow
def test_profile_keeps_going_past_a_failing_variant(synthetic_build: Path, tmp_path: Path) -> None:
    """A variant SUMO refuses (or crashes on) is a row with its error; the others still run."""
    bad = Variant("bad", ("--no-such-option", "1"))
    rows = profile(synthetic_build, [bad], windows=[(25200, None)], window_s=60,
                   work=tmp_path / "runs")  # fmt: skip
    assert [r["variant"] for r in rows] == ["base", "bad", "base"]
    assert "no-such-option" in rows[1]["error"]
    assert all(r["running"] > 0 for r in (rows[0], rows[2]))
    assert len((tmp_path / "runs" / "rows.jsonl").read_text().splitlines()) == 3


@pytest.mark.slow
def test_own_state_variant_warms_up_under_its_options(
    synthetic_build: Path, tmp_path: Path
) -> None:
    """no-internal-links cannot load the base's state (saved with internal lanes); with
    ``own_state`` it warms up its own over the same span and starts as warm as base."""
    cfg = synthetic_build / "synthetic.sumocfg"
    state = save_window_state(cfg, begin=25200, warmup_s=300, out=tmp_path / "s.xml.gz")
    from_base = Variant("nil-from-base-state", ("--no-internal-links", "true"))
    rows = profile(synthetic_build, [VARIANT_BY_NAME["no-internal-links"], from_base],
                   windows=[(25500, state)], window_s=60, work=tmp_path / "runs",
                   warmup_s=300, ref_every=2)  # fmt: skip
    by = {r["variant"]: r for r in rows}
    assert "error" in by["nil-from-base-state"]
    own = by["no-internal-links"]
    assert "error" not in own, own
    assert (tmp_path / "runs" / "state_25500_no-internal-links.xml.gz").exists()
    cold = run_window(synthetic_build, VARIANT_BY_NAME["base-cold"], begin=25500, window_s=60,
                      state=None, work=tmp_path / "cold")  # fmt: skip
    # warmed up for 5 minutes: far more vehicles on the net than a cold start's first minute
    assert own["running"] > 0.8 * by["base"]["running"] > cold["running"]


def test_a_run_past_the_timeout_is_stopped(synthetic_build: Path, tmp_path: Path) -> None:
    """A variant many times slower than base (CH here) is stopped, and says so."""
    with pytest.raises(RuntimeError, match=r"stopped after \d+ s wall"):
        run_window(synthetic_build, VARIANT_BY_NAME["base"], begin=25200, window_s=7200,
                   state=None, work=tmp_path, timeout_s=1.0)  # fmt: skip


_MESO_PROBE = """
import sys, libsumo as t
from patrol_io.sumo_home import binary, ensure_sumo_env
ensure_sumo_env()
t.start([binary("sumo"), "-c", sys.argv[1], "--begin", "25200", "--no-warnings", "true",
         "--mesosim", "true"])
edges = [e for e in t.edge.getIDList() if not e.startswith(":")]
r = t.simulation.findRoute(edges[0], edges[40]).edges
t.route.add("pr", r)
t.vehicle.add("p", "pr", typeID=sys.argv[2], depart="now", departSpeed="0")
t.simulationStep()
t.vehicletype.copy(sys.argv[2], "scan")
t.vehicletype.setMaxSpeed("scan", 4.0)
t.vehicle.setType("p", "scan")
print("setType", t.vehicle.getTypeID("p"))
t.vehicle.setStop("p", r[1], pos=t.lane.getLength(r[1] + "_0") - 1.0, duration=1e7, flags=1)
for _ in range(60):
    t.simulationStep()
print("stop", t.vehicle.getRoadID("p") == r[1], t.vehicle.getSpeed("p"), t.vehicle.getStopState("p"))
t.vehicle.resume("p")
for _ in range(60):
    t.simulationStep()
print("resumed", t.vehicle.getRoadID("p") == r[1], t.vehicle.getLanePosition("p"))
print("fuel", t.vehicle.getFuelConsumption("p") > 0, t.vehicle.getDistance("p") > 0)
t.vehicle.add("q", "pr", typeID=sys.argv[2], depart="now", departSpeed="0")
t.simulationStep()
t.vehicle.setMaxSpeed("q", 4.0)  # works once; the env re-adds the patrol under its id
t.vehicle.remove("q")
t.simulationStep()
t.vehicle.add("q", "pr", typeID=sys.argv[2], depart="now", departSpeed="0")
t.simulationStep()
try:
    t.vehicle.setMaxSpeed("q", 4.0)
    print("setMaxSpeed again ok")
except Exception:  # FatalTraCIError: its singular vType outlived the removed vehicle
    print("setMaxSpeed again refused")
"""


@pytest.mark.slow
def test_meso_lacks_what_the_env_drives_the_patrol_with(synthetic_build: Path) -> None:
    """Why there is no traffic='meso' (docs/networks.md, "Profile"): under --mesosim the
    patrol's stops are neither reported nor resumed, and its speed cap fails once the
    patrol was re-added. When this fails, SUMO's meso may carry the env: look again."""
    import sys

    from patrol_io.vehicle import PATROL_VTYPE

    done = subprocess.run(
        [sys.executable, "-c", _MESO_PROBE, str(synthetic_build / "synthetic.sumocfg"),
         PATROL_VTYPE], capture_output=True, text=True, check=False,
    )  # fmt: skip
    out = dict(line.split(" ", 1) for line in done.stdout.splitlines() if " " in line)
    assert out.get("setMaxSpeed") == "again refused", done.stdout + done.stderr[-2000:]
    assert out["setType"] == "scan"  # a scan vType instead works
    assert out["stop"] == "True 0.0 0"  # halted on the stop's edge, stop state not reported
    assert out["resumed"] == "True 0.0"  # resume does not release it; no lane position
    assert out["fuel"] == "True True"  # fuel and odometer are counted (per segment)
