"""PatrolEnv: one patrol AV in SUMO traffic, choosing the next block to drive.

Semantics (formulas and details in docs/environment.md):

- A *decision* is due when the patrol enters an edge whose end junction has
  more than one exit (or when a dwell or a refuelling stop is about to end).
  ``step`` runs SUMO until the next decision — a variable-length macro step;
  ``info["elapsed_s"]`` is the simulated time it took, so agents can discount
  by γ^(Δt/τ) (semi-MDP) instead of per decision.
- Actions: ``Discrete(2·(K+1))``; ``a // 2`` is the slot (K exits of the coming
  junction sorted by clockwise turning angle, then the dwell slot K) and
  ``a % 2`` the scan flag. ``info["action_mask"]`` / the ``action_mask``
  observation key mark valid actions; an invalid action is mapped to the
  nearest valid slot and counted, never an error.
- ``terminated``: the tank ran dry (or the patrol was lost by SUMO and could
  not be re-inserted). ``truncated``: the shift ended. These differ for
  bootstrapping: a truncated shift still has value beyond its end.
- ``reset(seed=…)`` reloads the running SUMO (``load``) with that seed: same
  seed, same episode, bit for bit.
"""

from __future__ import annotations

import datetime as dt
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from enum import IntEnum
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pandas as pd
from gymnasium import spaces
from traci import constants as tc

from patrol_io.risk_names import table_path
from patrol_io.scenario_file import scenario_file
from patrol_sim.idleness import IdlenessTracker
from patrol_sim.incidents import (
    EpisodeIncidents,
    InterceptionTracker,
    replay_from_file,
    sample_from_risk,
)
from patrol_sim.network import RoadNetwork
from patrol_sim.reach import ReachFeatures
from patrol_sim.reward import RewardWeights, StepAccount, coverage
from patrol_sim.risk import HourlyRisk, RiskTableError
from patrol_sim.scenario import Scenario, load_scenario
from patrol_sim.sumo_backend import SumoBackend, episode_sumo_args
from patrol_sim.telemetry import N_TELEMETRY, GnssZone, Telemetry, TelemetryConfig
from patrol_sim.traffic import SpeedReplay

PATROL_ID = "patrol_0"
SHIFTS = {"DAY": (7, 15), "EVENING": (15, 23), "MIDNIGHT": (23, 31)}

OBS_HIGH = 100.0
OBS_MODES = ("local", "reach", "paper")

# Bits of vehicle.getStopState (SUMO's TraCI docs; traci.constants has the setStop
# flags, which differ: STOP_PARKING_AREA is 0x40 there, the state bit 0x80 here)
STOPSTATE_STOPPED = 0x01
STOPSTATE_PARKING_AREA = 0x80


class Mode(IntEnum):
    """What the patrol is doing between decisions; each has its own per-step handler."""

    DRIVE = 0  # driving the chosen exit (or through one-exit junctions)
    DWELL_TRIP = 1  # braking to the dwell stop at the end of the block
    DWELLING = 2  # parked for dwell_s
    REFUEL_TRIP = 3  # on the fixed route to the nearest station
    REFUELING = 4  # parked at the station for refuel_time_s


# what the env reads of the patrol each SUMO step (one subscription, no per-step calls)
PATROL_VARS = (
    tc.VAR_ROAD_ID,
    tc.VAR_POSITION,
    tc.VAR_SPEED,
    tc.VAR_FUELCONSUMPTION,
    tc.VAR_DISTANCE,
    tc.VAR_STOPSTATE,
)
SIM_VARS = (tc.VAR_TELEPORT_STARTING_VEHICLES_IDS, tc.VAR_ARRIVED_VEHICLES_IDS)


@dataclass
class EnvConfig:
    """Everything an experiment may set; defaults give the study's setting."""

    shift: str = "EVENING"
    dates: list[str] | None = None  # YYYY-MM-DD; default: the scenario's date window
    obs_mode: str = "local"  # local | reach (local + what each exit leads to) | paper
    k_slots: int = 6  # direction slots; must cover the widest junction
    dwell_s: float = 300.0  # Koper stop length
    scan_speed: float = 8.33  # m/s cap while scanning
    intercept_radius_m: float = 40.0
    scan_radius_m: float = 80.0
    intercept_window_s: float = 900.0
    incidents: str = "auto"  # auto (replay if there is a file) | replay | sample | none
    incidents_file: str | None = None  # overrides the scenario's incidents file (held-out data)
    # a risk folder (edge_risk.parquet, zone_risk.parquet for obs "paper") that replaces the
    # scenario's tables: another forecast steering the same scenario (forecast-to-patrol)
    risk_dir: str | None = None
    # a risk folder under which the metric scored_risk_covered is measured (the same formula as
    # risk_covered); None: the risk the policy sees. The policy and the reward never read it
    score_risk_dir: str | None = None
    refuel_threshold: float = 0.15  # tank share that sends the patrol to a station
    refuel_time_s: float = 300.0
    # micro: the scenario's background traffic, simulated (the reference); replay: its
    # recorded edge speeds in a patrol-only simulation (patrol nets traffic); none: no traffic
    traffic: str = "micro"
    background_traffic: bool = True  # False means traffic="none" (older configs)
    backend: str = "libsumo"  # libsumo | traci
    gui: bool = False
    top_risk_share: float = 0.1  # edges whose idleness is reported
    record_every_s: float = 5.0  # trajectory sampling for maps
    tank_l: float | None = None  # override the vType's patrol.tank_l
    max_reinsert_wait_s: float = 300.0
    # a folder: each episode writes the patrol's SUMO FCD and tripinfo there, to replay in
    # sumo-gui (reset option "episode_tag" names the files; default DATE_SHIFT_SEED)
    sumo_output: str | None = None
    reward: RewardWeights = field(default_factory=RewardWeights)
    telemetry: TelemetryConfig = field(default_factory=TelemetryConfig)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> EnvConfig:
        d = dict(d)
        reward = RewardWeights(**d.pop("reward", {}))
        tel = dict(d.pop("telemetry", {}))
        zones = [GnssZone(**z) for z in tel.pop("gnss_zones", [])]
        telemetry = TelemetryConfig(gnss_zones=zones, **tel)
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"unknown env settings: {sorted(unknown)}")
        return cls(reward=reward, telemetry=telemetry, **d)


def _traffic_mode(cfg: EnvConfig) -> str:
    if cfg.traffic not in ("micro", "replay", "none"):
        msg = f"traffic must be 'micro', 'replay' or 'none', not {cfg.traffic!r}"
        raise ValueError(msg)
    if not cfg.background_traffic:
        if cfg.traffic == "replay":
            msg = "background_traffic=False means traffic='none'; it contradicts traffic='replay'"
            raise ValueError(msg)
        return "none"
    return cfg.traffic


class PatrolEnv(gym.Env):
    # watching a policy is sumo-gui's job (backend="traci", gui=True), not render()
    metadata = {"render_modes": []}

    def __init__(
        self,
        scenario: str | Path | Scenario,
        config: EnvConfig | None = None,
        *,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        super().__init__()
        cfg = config or EnvConfig()
        if overrides:
            cfg = replace(cfg, **overrides)
        if cfg.shift not in SHIFTS:
            raise ValueError(f"shift must be one of {list(SHIFTS)}, not {cfg.shift!r}")
        if cfg.obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode must be one of {list(OBS_MODES)}, not {cfg.obs_mode!r}")
        self.cfg = cfg
        self.traffic = _traffic_mode(cfg)
        self.render_mode = render_mode
        self.scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        sc = self.scenario
        self.road = RoadNetwork.load(sc.net)
        if self.road.max_exits > cfg.k_slots:
            msg = (
                f"{sc.net}: a junction has {self.road.max_exits} exits but k_slots={cfg.k_slots}; "
                f"set k_slots >= {self.road.max_exits} for this experiment"
            )
            raise ValueError(msg)
        self.K = cfg.k_slots
        self.n_actions = 2 * (self.K + 1)
        tables = self._risk_tables(cfg.risk_dir)
        self.edge_risk = HourlyRisk.from_parquet(
            tables["edge_risk"], "edge_id", known=self.road.index
        )
        self.score_risk = (
            HourlyRisk.from_parquet(
                self._risk_tables(cfg.score_risk_dir)["edge_risk"], "edge_id", known=self.road.index
            )
            if cfg.score_risk_dir
            else None
        )
        nz = self.edge_risk.risk[self.edge_risk.risk > 0]
        self.risk_scale = float(np.quantile(nz, 0.99)) if nz.size else 1.0
        self._reach = (
            ReachFeatures(self.road, risk_scale=self.risk_scale, idle_cap_s=cfg.reward.idle_cap_s)
            if cfg.obs_mode == "reach"
            else None
        )
        self.zone_risk: HourlyRisk | None = None
        if cfg.obs_mode == "paper":
            if "zone_risk" not in tables:
                raise RiskTableError(
                    f"{scenario_file(sc.root)}: obs_mode 'paper' needs risk.zone_risk"
                )
            self.zone_risk = HourlyRisk.from_parquet(tables["zone_risk"], "zone_id")
            znz = self.zone_risk.risk[self.zone_risk.risk > 0]
            self.zone_scale = float(np.quantile(znz, 0.99)) if znz.size else 1.0
        self.dates = [dt.date.fromisoformat(d) for d in cfg.dates] if cfg.dates else sc.dates()
        self.tank_l = float(cfg.tank_l if cfg.tank_l is not None else sc.patrol.tank_l)
        self.telemetry = Telemetry(cfg.telemetry, self._gnss_ceiling(cfg.telemetry.gnss_zones))
        self.action_space = spaces.Discrete(self.n_actions)
        dim = self._obs_dim()
        self.observation_space = spaces.Dict(
            {
                # features are normalised (risk by its 99th percentile), so most lie in
                # [-1, 1]; rare risk peaks can exceed 1 and are clipped at OBS_HIGH
                "observation": spaces.Box(-1.0, OBS_HIGH, shape=(dim,), dtype=np.float32),
                "action_mask": spaces.MultiBinary(self.n_actions),
            }
        )
        self.backend = SumoBackend(cfg.backend, gui=cfg.gui)
        self._replay = (
            SpeedReplay.load(sc, self.road.ids, self.road.speed)
            if self.traffic == "replay"
            else None
        )
        self._replay_next = np.inf
        self._empty_routes: Path | None = None
        self.sumo_output: dict[str, str] | None = None  # this episode's SUMO output files
        self._episode_open = False
        self._pair_routes: dict[tuple[int, int], str] = {}  # SUMO route ids, this episode
        # the farthest the patrol drives in one SUMO step: its vType's maxSpeed caps its speed
        self._step_reach_m = sc.patrol.max_speed * float(sc.sim.get("step_length", 1.0))
        self._continuations: dict[int, list[int]] = {}
        self._plan: list[int] = []  # the edges of the patrol's SUMO route ...
        self._plan_at = 0  # ... and where self.cur is on it
        self._teleported = False
        handlers = {
            Mode.DRIVE: self._step_drive,
            Mode.DWELL_TRIP: self._step_dwell_trip,
            Mode.DWELLING: self._step_dwelling,
            Mode.REFUEL_TRIP: self._step_refuel_trip,
            Mode.REFUELING: self._step_refueling,
        }
        self._mode_handlers = tuple(handlers[m] for m in Mode)  # indexed by the mode's value

    def _risk_tables(self, folder: str | None) -> dict[str, Path]:
        """The risk tables of ``folder`` (``<kind>.parquet``), or the scenario's own (None)."""
        if folder is None:
            return dict(self.scenario.risk)
        return {k: table_path(folder, k) for k in ("edge_risk", "zone_risk")}

    # ------------------------------------------------------------------ spaces
    def _obs_dim(self) -> int:
        if self.cfg.obs_mode in ("local", "reach"):
            return (self.K + 1) * 4 + N_TELEMETRY + 3 + (self.K if self._reach else 0)
        assert self.zone_risk is not None
        return len(self.road.node_ids) + len(self.zone_risk.keys) + N_TELEMETRY

    def _gnss_ceiling(self, zones: list[GnssZone]) -> np.ndarray:
        ceiling = np.ones(self.road.n_edges, dtype=float)
        for z in zones:
            zx, zy = self.road.lonlat_to_xy(np.array([z.lon]), np.array([z.lat]))
            d = np.hypot(self.road.mid_xy[:, 0] - zx[0], self.road.mid_xy[:, 1] - zy[0])
            ceiling = np.where(d <= z.radius_m, np.minimum(ceiling, z.confidence), ceiling)
        return ceiling

    # ------------------------------------------------------------------- reset
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        opts = options or {}
        rng = self.np_random
        sc = self.scenario
        date = (
            dt.date.fromisoformat(str(opts["date"]))
            if "date" in opts
            else self.dates[int(rng.integers(len(self.dates)))]
        )
        shift = str(opts.get("shift", self.cfg.shift))
        if shift not in SHIFTS:
            raise ValueError(f"shift must be one of {list(SHIFTS)}, not {shift!r}")
        starts = sc.patrol.start_edges
        start_edge = (
            str(opts["start_edge"])
            if "start_edge" in opts
            else starts[int(rng.integers(len(starts)))]
        )
        if start_edge not in self.road.index:
            raise ValueError(f"start edge {start_edge!r} is not a drivable edge of {sc.net}")
        sumo_seed = int(rng.integers(0, 2**31 - 1))

        midnight = pd.Timestamp(date).tz_localize(sc.timezone)
        h0, h1 = SHIFTS[shift]
        # wall-clock shift hours; SUMO time is seconds since local midnight (DST-correct)
        start_local = midnight.replace(hour=h0)
        if h1 >= 24:
            nxt = pd.Timestamp(date + dt.timedelta(days=1)).tz_localize(sc.timezone)
            end_local = nxt.replace(hour=h1 - 24)
        else:
            end_local = midnight.replace(hour=h1)
        self.t0 = float((start_local - midnight).total_seconds())
        self.t_end = float((end_local - midnight).total_seconds())
        if self.t_end > sc.demand_end_s and self.traffic == "micro":
            raise ValueError(
                f"{sc.root}: demand ends at {sc.demand_end_s} s, before the shift's end"
            )
        n_hours = int(np.ceil((self.t_end - self.t0) / 3600))
        epoch0 = int(start_local.tz_convert("UTC").timestamp())
        what = f"the {shift} shift of {date.isoformat()}"
        rows = self.edge_risk.hour_rows(epoch0, n_hours, what=what)
        self.risk_hours = self.edge_risk.risk[rows]  # [H, E]
        self.score_hours = (  # what scored_risk_covered measures: the policy never reads it
            self.score_risk.risk[self.score_risk.hour_rows(epoch0, n_hours, what=what)]
            if self.score_risk is not None
            else self.risk_hours
        )
        if self.zone_risk is not None:
            self.zone_hours = self.zone_risk.risk[
                self.zone_risk.hour_rows(epoch0, n_hours, what=what)
            ]
        mean_risk = self.risk_hours.mean(axis=0)
        n_top = max(1, int(round(self.cfg.top_risk_share * self.road.n_edges)))
        self.top_edges = np.argsort(-mean_risk, kind="stable")[:n_top]
        self._is_top = np.zeros(self.road.n_edges, dtype=bool)
        self._is_top[self.top_edges] = True

        self.sumo_output = self._output_files(opts.get("episode_tag"), date, shift, sumo_seed)
        self.backend.start_or_load(self._sumo_args(sumo_seed))
        self._pair_routes.clear()  # load dropped the routes added by the last episode
        conn = self.backend.conn
        self._conn = conn
        if self._replay is not None:
            self._speeds = self._replay.shift_speeds(shift)
            nominal = (SHIFTS[shift][1] - SHIFTS[shift][0]) * 3600
            if self._replay.recorded_s(shift) < nominal:  # a partial recording ends the shift
                self.t_end = min(self.t_end, self.t0 + self._replay.recorded_s(shift))
            self._speed_now = self.road.speed.copy()  # what load left on the edges
            self._route_edges: tuple[int, ...] | None = ()
            self._replay_next = self.t0  # interval 0 from the first step
            self.t = self.t0
            self._replay_interval()
        self.date, self.shift, self.start_edge, self.sumo_seed = date, shift, start_edge, sumo_seed
        self.midnight = midnight

        # episode state
        self.t = self.t0
        self.step_len = float(sc.sim.get("step_length", 1.0))
        self.fuel_l = self.tank_l
        self.mode = Mode.DRIVE
        self.stop_until = 0.0
        self.scan = False
        self.cur = self.road.index[start_edge]
        self.cur_entry_idle = 0.0
        self.idle = IdlenessTracker(self.road.n_edges, self.t0)
        self.incidents = self._episode_incidents(rng, epoch0)
        self.tracker = InterceptionTracker(self.incidents, self.cfg.intercept_window_s)
        self._next_incident_t = float(self.incidents.t[0]) if self.incidents.n else np.inf
        self.stats: dict[str, Any] = {
            "km": 0.0,
            "fuel_l": 0.0,
            "refuels": 0,
            "risk_covered": 0.0,
            "scored_risk_covered": 0.0,
            "intercepted": 0,
            "intercepted_severity": 0.0,
            "invalid_actions": 0,
            "teleports": 0,
            "reinsertions": 0,
            "short_edges_crossed": 0,
            "stuck_events": 0,
            "decisions": 0,
            "dwells": 0,
            "scans": 0,
            "reward": 0.0,
            "first_hotspot_s": None,
        }
        self._last_odo = 0.0
        self._x = self._y = 0.0
        self._traj: list[tuple[float, float, float]] = []
        self._next_record = self.t0
        self.visits: list[tuple[float, int]] = []
        self._stopped_since: float | None = None
        self._dwell_started = self.t0

        self._insert_patrol(start_edge)
        acct = StepAccount()
        self._enter_edge(self.cur, acct)
        due = self._decision_due_on_entry()
        terminated, truncated = (True, False) if due is None else (False, False)
        if due is False:
            terminated, truncated = self._advance(acct)
        self._episode_open = True
        obs = self._observe()
        info = self._info(acct, 0.0, invalid=False)
        if terminated or truncated:
            info["episode"] = self._end_episode()
        return obs, info

    def _sumo_args(self, seed: int) -> list[str]:
        args = episode_sumo_args(self.scenario, begin=self.t0, end=self.t_end + 60, seed=seed)
        if self.traffic != "micro":  # patrol-only simulation
            if self._empty_routes is None:
                import tempfile

                with tempfile.NamedTemporaryFile("w", suffix=".rou.xml", delete=False) as fd:
                    fd.write("<routes/>\n")
                self._empty_routes = Path(fd.name)
            args += ["--route-files", str(self._empty_routes)]
        if self.sumo_output is not None:  # the patrol's only: the traffic is the scenario's
            args += [
                "--fcd-output", self.sumo_output["fcd_output"], "--device.fcd.explicit", PATROL_ID,
                "--tripinfo-output", self.sumo_output["tripinfo_output"],
                "--device.tripinfo.explicit", PATROL_ID,
                "--tripinfo-output.write-unfinished", "true",  # a patrol drives till the end
            ]  # fmt: skip
        return args

    def _output_files(
        self, tag: object, date: dt.date, shift: str, seed: int
    ) -> dict[str, str] | None:
        """The episode's FCD and tripinfo paths under ``cfg.sumo_output`` (None: no output)."""
        if self.cfg.sumo_output is None:
            return None
        stem = Path(self.cfg.sumo_output) / str(tag or f"{date.isoformat()}_{shift}_{seed}")
        stem.parent.mkdir(parents=True, exist_ok=True)
        return {f"{kind}_output": f"{stem}.{kind}.xml" for kind in ("fcd", "tripinfo")}

    def _end_episode(self) -> dict[str, Any]:
        """The episode's metrics; with SUMO output, closes SUMO, which completes the files."""
        metrics = self.episode_metrics()
        if self.sumo_output is not None:
            metrics.update(self.sumo_output)
            self.backend.close()  # the next reset starts SUMO again
        return metrics

    def _episode_incidents(self, rng: np.random.Generator, epoch0: int) -> EpisodeIncidents:
        mode = self.cfg.incidents
        file = Path(self.cfg.incidents_file) if self.cfg.incidents_file else self.scenario.incidents
        if mode == "auto":
            mode = "replay" if file is not None else "sample"
        if mode == "none":
            empty = np.zeros(0)
            return EpisodeIncidents(empty, empty, empty, empty, np.zeros(0, dtype=np.int64))
        if mode == "replay":
            if file is None or not file.exists():
                msg = (
                    "incident replay needs an incidents file (the scenario's 'incidents' or "
                    f"EnvConfig.incidents_file); got {file}"
                )
                raise ValueError(msg)
            return replay_from_file(
                file,
                start_utc=self.midnight.tz_convert("UTC"),
                t_from=self.t0,
                t_to=self.t_end,
                lonlat_to_xy=self.road.lonlat_to_xy,
            )
        if mode == "sample":
            return sample_from_risk(rng, self.risk_hours, self.t0, self.road.shapes)
        raise ValueError(f"incidents must be auto, replay, sample or none, not {mode!r}")

    def _insert_patrol(self, edge_id: str) -> None:
        c = self._conn
        rid = f"patrol_route_{self.stats['reinsertions']}_{edge_id}"  # one per edge tried
        c.route.add(rid, [edge_id])
        c.vehicle.add(
            PATROL_ID, rid, typeID=self.scenario.patrol.vtype, depart="now", departLane="best",
            departPos="base", departSpeed="0",
        )  # fmt: skip
        c.vehicle.subscribe(PATROL_ID, PATROL_VARS)
        c.simulation.subscribe(SIM_VARS)
        self._set_plan([self.road.index[edge_id]])
        if self._replay is not None:
            self._route_edges = (self.road.index[edge_id],)
            self._sync_speeds(self._route_edges)
        self._vmax = self.scenario.patrol.max_speed
        self._last_odo = 0.0
        # run until SUMO has inserted it (a blocked lane can delay departure)
        waited = 0.0
        while True:
            self._sim_step()
            res = c.vehicle.getSubscriptionResults(PATROL_ID)
            if res and res[tc.VAR_ROAD_ID] == edge_id:
                self._x, self._y = res[tc.VAR_POSITION]
                return
            waited += self.step_len
            if waited > self.cfg.max_reinsert_wait_s:
                c.vehicle.remove(PATROL_ID)  # still waiting to depart: withdraw it
                msg = f"patrol could not be inserted on {edge_id!r} within {waited:.0f} s"
                raise RuntimeError(msg)

    def _sim_step(self) -> None:
        self.backend.step()
        self.t += self.step_len
        if self.t >= self._replay_next:
            self._replay_interval()

    def _replay_interval(self) -> None:
        """Enter the next recording interval (replay mode).

        Lazily: SUMO gets the interval's speed only on the edges the patrol can
        feel — its route (set again at each decision) and the exits it observes —
        not on every edge of the city at every boundary. Routing (to a station,
        out of a dead end) first brings every edge up to date.
        """
        assert self._replay is not None
        # by time since the shift's start; a longer (DST) shift keeps the last interval
        k = min(int((self.t - self.t0) // self._replay.period_s), len(self._speeds) - 1)
        self._speed_target = self._speeds[k]
        self._replay_next = self.t0 + (k + 1) * self._replay.period_s
        self._sync_speeds(self._route_edges)

    def _sync_speeds(self, edges: Sequence[int] | None) -> None:
        """Give these edges (None: all) the current interval's replayed speed in SUMO."""
        if self._replay is None:
            return
        target, now = self._speed_target, self._speed_now
        todo = np.flatnonzero(target != now).tolist() if edges is None else edges
        set_speed, ids = self._conn.edge.setMaxSpeed, self.road.ids
        for j in todo:
            if now[j] != target[j]:
                set_speed(ids[j], float(target[j]))
                now[j] = target[j]

    # -------------------------------------------------------------------- step
    def action_masks(self) -> np.ndarray:
        """Valid actions as booleans (sb3-contrib / TorchRL ActionMask convention)."""
        n_exits = len(self.road.succ[self.cur])
        mask = np.zeros(self.n_actions, dtype=bool)
        mask[: 2 * n_exits] = True
        mask[2 * self.K : 2 * self.K + 2] = True  # dwell
        return mask

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        if not self._episode_open:
            raise RuntimeError("call reset() before step() (the episode has ended)")
        a = int(np.asarray(action).reshape(-1)[0]) if np.ndim(action) else int(action)
        slot, scan = divmod(a, 2) if 0 <= a < self.n_actions else (-1, 0)
        n_exits = len(self.road.succ[self.cur])
        invalid = not (0 <= slot < n_exits or slot == self.K)
        if invalid:
            self.stats["invalid_actions"] += 1
            slot = min(max(slot, 0), n_exits - 1) if n_exits else self.K
            scan = int(scan) & 1
        self.stats["decisions"] += 1
        t_start = self.t
        acct = StepAccount()
        try:
            self._set_scan(bool(scan))
            if slot == self.K and not self._start_dwell():
                self.stats["invalid_actions"] += 1  # too close to the junction to stop: drive on
                invalid = True
                slot = 0
            if slot != self.K:
                self._drive_to(self.road.succ[self.cur][slot])
            due: bool | None = False
        except self.backend.exception:
            if PATROL_ID in self._conn.vehicle.getIDList():
                raise
            due = self._reinsert(acct)  # SUMO removed the patrol since the last decision
        if due is None:
            terminated, truncated = True, False
        elif due:
            terminated, truncated = False, False
        else:
            terminated, truncated = self._advance(acct)
        acct.hours = (self.t - t_start) / 3600.0
        reward = acct.reward(self.cfg.reward)
        self.stats["reward"] += float(reward)
        obs = self._observe()
        info = self._info(acct, self.t - t_start, invalid=invalid)
        info["mapped_action"] = 2 * slot + int(scan)
        if terminated or truncated:
            self._episode_open = False
            info["episode"] = self._end_episode()
        return obs, float(reward), terminated, truncated, info

    def _set_scan(self, scan: bool) -> None:
        if scan != self.scan:
            self._conn.vehicle.setMaxSpeed(PATROL_ID, self.cfg.scan_speed if scan else self._vmax)
            self.scan = scan
        if scan:
            self.stats["scans"] += 1

    def _drive_to(self, nxt: int) -> None:
        c = self._conn
        self._route_next(self.cur, nxt)
        if self.mode in (Mode.DWELLING, Mode.REFUELING):
            c.vehicle.resume(PATROL_ID)
        self.mode = Mode.DRIVE

    def _route_next(self, cur: int, nxt: int) -> None:
        """Route the patrol over its edge and then ``nxt`` (and a provisional continuation).

        SUMO removes a vehicle that reaches the end of its route, so a route must
        reach farther than the patrol drives in one step: when ``nxt`` is shorter,
        the route goes on straight ahead (:meth:`_continuation`) and the decision
        at the next edge the patrol is seen on replaces the rest.

        By route id: SUMO adds each (edge, exit) route once per episode, and
        ``setRouteID`` costs a sixth of ``setRoute`` with a new edge list (which
        builds a new route each call; measured in docs/benchmarks.md).
        """
        plan = [cur, nxt, *self._continuation(nxt)]
        self._set_plan(plan)
        if self._replay is not None:
            self._route_edges = tuple(plan)
            self._sync_speeds(self._route_edges)
        rid = self._pair_routes.get((cur, nxt))
        if rid is None:
            rid = self._pair_routes[(cur, nxt)] = f"patrol_next_{cur}_{nxt}"
            self._conn.route.add(rid, [self.road.ids[j] for j in plan])
        self._conn.vehicle.setRouteID(PATROL_ID, rid)

    def _continuation(self, nxt: int) -> list[int]:
        """Edges straight ahead of ``nxt`` until the route beyond the current edge is
        longer than one step's drive (none for an edge that long by itself)."""
        cont = self._continuations.get(nxt)
        if cont is None:
            cont = []
            reach, j = float(self.road.length[nxt]), nxt
            while reach <= self._step_reach_m and self.road.succ[j]:
                angles = self.road.succ_angle[j]
                j = self.road.succ[j][int(np.argmin(np.abs(angles)))]
                cont.append(j)
                reach += float(self.road.length[j])
            self._continuations[nxt] = cont
        return cont

    def _set_plan(self, edges: list[int]) -> None:
        """The patrol's new SUMO route; it starts on the current edge."""
        self._plan = edges
        self._plan_at = 0
        self._teleported = False

    def _start_dwell(self) -> bool:
        """Stop at the end of the current block for dwell_s (parked off the lane)."""
        self.stats["dwells"] += 1
        if self.mode in (Mode.DWELLING, Mode.REFUELING):
            self.mode = Mode.DWELLING
            self.stop_until = self.t + self.cfg.dwell_s
            return True
        c = self._conn
        edge = self.road.ids[self.cur]
        length = float(self.road.length[self.cur])
        try:
            c.vehicle.setStop(
                PATROL_ID, edge, pos=max(length - 1.0, 0.1), laneIndex=0, duration=1e7,
                flags=tc.STOP_PARKING,
            )  # fmt: skip
        except self.backend.exception:
            return False  # too close to the stop to brake: not possible here
        self.mode = Mode.DWELL_TRIP
        return True

    # ------------------------------------------------------------- simulation
    def _advance(self, acct: StepAccount) -> tuple[bool, bool]:
        """Run SUMO until a decision is due; return (terminated, truncated).

        Each SUMO step reads the patrol's subscription once and books what every
        mode shares (teleports, fuel, odometer, position, interceptions); then the
        handler of the current :class:`Mode` decides whether the macro step ends.
        """
        sim_step = self.backend.step
        vehicle, simulation = self._conn.vehicle, self._conn.simulation
        handlers = self._mode_handlers
        density = self.scenario.patrol.fuel_density_g_l
        dt_s = self.step_len
        stats = self.stats
        index = self.road.index
        ROAD, POS, FUEL, DIST = (
            tc.VAR_ROAD_ID,
            tc.VAR_POSITION,
            tc.VAR_FUELCONSUMPTION,
            tc.VAR_DISTANCE,
        )
        TELEPORTED, ARRIVED = tc.VAR_TELEPORT_STARTING_VEHICLES_IDS, tc.VAR_ARRIVED_VEHICLES_IDS
        while True:
            if self.t >= self.t_end:
                self._finish_dwell(acct)
                return False, True
            sim_step()
            t = self.t = self.t + dt_s
            if t >= self._replay_next:
                self._replay_interval()
            res = vehicle.getSubscriptionResults(PATROL_ID)
            sim_res = simulation.getSubscriptionResults()
            if PATROL_ID in sim_res.get(TELEPORTED, ()):
                stats["teleports"] += 1
                self._teleported = True
            road = res[ROAD] if res else ""
            # gone (arrived, removed) or pushed onto an edge the patrol may not drive
            lost = not res or PATROL_ID in sim_res.get(ARRIVED, ())
            if lost or (road and road[0] != ":" and road not in index):
                due = self._reinsert(acct)
                if due is None:
                    return True, False
                if due:
                    return False, False
                continue
            if not road:  # teleporting: not on the network this step
                continue
            # mg/s -> l; the last step of a drying tank drains what is left, no more
            fuel = min(res[FUEL] * dt_s / 1000.0 / density, self.fuel_l)
            self.fuel_l -= fuel
            acct.fuel_l += fuel
            stats["fuel_l"] += fuel
            odo = res[DIST]
            if odo >= self._last_odo:
                stats["km"] += (odo - self._last_odo) / 1000.0
            self._last_odo = odo
            x, y = self._x, self._y = res[POS]
            if t >= self._next_record:
                self._traj.append((t, x, y))
                self._next_record = t + self.cfg.record_every_s
            if self._next_incident_t <= t or self.tracker.open:
                self._intercept(acct, x, y)
            if self.fuel_l <= 0.0:
                self.fuel_l = 0.0
                acct.ran_dry = True
                return True, False
            done = handlers[self.mode](road, res, acct)
            if done is not None:
                return done

    def _intercept(self, acct: StepAccount, x: float, y: float) -> None:
        radius = self.cfg.scan_radius_m if self.scan else self.cfg.intercept_radius_m
        gained = self.tracker.update(self.t, x, y, radius)
        nxt = self.tracker.next
        self._next_incident_t = float(self.incidents.t[nxt]) if nxt < self.incidents.n else np.inf
        if gained:
            acct.intercepted += gained
            self.stats["intercepted_severity"] += gained
            self.stats["intercepted"] = int(self.tracker.caught.sum())

    # Per-mode step handlers: None to go on, or (terminated, truncated) to end the macro step.
    def _step_drive(
        self, road: str, res: dict[int, Any], acct: StepAccount
    ) -> tuple[bool, bool] | None:
        if res[tc.VAR_SPEED] < 0.1:
            if self._stopped_since is None:
                self._stopped_since = self.t
            # the one step nearest 4 min (steps of 0.1 s never sum to exactly 240 s)
            elif abs(self.t - self._stopped_since - 240.0) < 0.5 * self.step_len:
                self.stats["stuck_events"] += 1
        else:
            self._stopped_since = None
        return self._on_road(road, acct)

    def _step_dwell_trip(
        self, road: str, res: dict[int, Any], acct: StepAccount
    ) -> tuple[bool, bool] | None:
        self._stopped_since = None
        if res[tc.VAR_STOPSTATE] & STOPSTATE_STOPPED:
            self.mode = Mode.DWELLING
            self.stop_until = self.t + self.cfg.dwell_s
            self._dwell_started = self.t
        return self._on_road(road, acct)

    def _step_dwelling(
        self, road: str, res: dict[int, Any], acct: StepAccount
    ) -> tuple[bool, bool] | None:
        self._stopped_since = None
        if self.t >= self.stop_until:
            self._finish_dwell(acct)
            self.cur_entry_idle = 0.0
            return False, False
        return self._on_road(road, acct)

    def _step_refuel_trip(
        self, road: str, res: dict[int, Any], acct: StepAccount
    ) -> tuple[bool, bool] | None:
        self._stopped_since = None
        if res[tc.VAR_STOPSTATE] & STOPSTATE_PARKING_AREA:
            self.mode = Mode.REFUELING
            self.stop_until = self.t + self.cfg.refuel_time_s
        return self._on_road(road, acct)

    def _step_refueling(
        self, road: str, res: dict[int, Any], acct: StepAccount
    ) -> tuple[bool, bool] | None:
        self._stopped_since = None
        if self.t >= self.stop_until:
            self.fuel_l = self.tank_l
            self.stats["refuels"] += 1
            self.cur = self.road.index[road]
            return False, False
        return self._on_road(road, acct)

    def _on_road(self, road: str, acct: StepAccount) -> tuple[bool, bool] | None:
        """The patrol is on ``road``: a new edge is entered, and maybe a decision is due."""
        if road == self.road.ids[self.cur] or road[0] == ":":
            return None
        j = self.road.index[road]
        self._cross_to(j, acct)
        self.cur = j
        self._enter_edge(j, acct)
        due = self._decision_due_on_entry()
        if due is None:
            return True, False
        return (False, False) if due else None

    def _cross_to(self, j: int, acct: StepAccount) -> None:
        """The patrol is on edge ``j`` of its route: book the edges it crossed unseen.

        An edge shorter than one step's drive can be entered and left within one
        SUMO step; the patrol drove it, so it counts as patrolled when the patrol is
        next seen (coverage, idleness, visits; km come from SUMO's odometer). Edges
        a teleport jumped over were not driven and are not booked.
        """
        plan, at = self._plan, self._plan_at
        try:
            k = plan.index(j, at + 1)
        except ValueError:  # off the known route (cannot happen without a teleport)
            self._set_plan([j])
            return
        if not self._teleported:
            for e in plan[at + 1 : k]:
                self._enter_edge(e, acct)
                self.stats["short_edges_crossed"] += 1
        self._teleported = False
        self._plan_at = k

    def _decision_due_on_entry(self) -> bool | None:
        """The patrol just entered ``self.cur``: is a decision due? None: it is stranded."""
        if self.mode == Mode.REFUEL_TRIP:
            return False  # the route to the station is fixed
        road = self.road.ids[self.cur]
        exits = self.road.succ[self.cur]
        if len(exits) == 1:  # no choice at this junction
            self._route_next(self.cur, exits[0])
            return False
        if self._need_fuel():
            self._go_refuel(road)
            if self.mode == Mode.REFUEL_TRIP:
                return False
        if not exits:  # dead end without turnaround: take the quickest way back
            return False if self._reroute_from_dead_end(road) else None
        return True

    def _enter_edge(self, j: int, acct: StepAccount) -> None:
        idle = self.idle.visit(j, self.t)
        self.cur_entry_idle = idle
        h = self._hour()
        risk = float(self.risk_hours[h, j])
        before = acct.covered
        acct.traversal(self.cfg.reward, risk, idle)
        self.stats["risk_covered"] += float(acct.covered - before)
        self.stats["scored_risk_covered"] += coverage(
            self.cfg.reward, float(self.score_hours[h, j]), idle
        )
        self.visits.append((self.t, j))
        if self.stats["first_hotspot_s"] is None and self._is_top[j]:
            self.stats["first_hotspot_s"] = self.t - self.t0

    def _finish_dwell(self, acct: StepAccount) -> None:
        """Credit the risk watched while dwelling; the block counts as patrolled."""
        if self.mode != Mode.DWELLING:
            return
        # ρ of each hour the dwell spans, for the part of the dwell in it (hours from t0)
        watched, scored, a, last = 0.0, 0.0, self._dwell_started, len(self.risk_hours) - 1
        while a < self.t:
            h = min(int((a - self.t0) // 3600), last)
            b = self.t if h == last else min(self.t, self.t0 + 3600.0 * (h + 1))
            watched += float(self.risk_hours[h, self.cur]) * (b - a) / 3600.0
            scored += float(self.score_hours[h, self.cur]) * (b - a) / 3600.0
            a = b
        acct.covered += watched
        self.stats["risk_covered"] += float(watched)
        self.stats["scored_risk_covered"] += scored
        self.idle.visit(self.cur, self.t)
        self._dwell_started = self.t

    def _need_fuel(self) -> bool:
        return self.fuel_l < self.cfg.refuel_threshold * self.tank_l

    def _go_refuel(self, road: str) -> None:
        c = self._conn
        self._sync_speeds(None)  # routing reads every edge's speed
        best = None
        for st in self.scenario.stations:
            r = c.simulation.findRoute(road, st.edge, vType=self.scenario.patrol.vtype)
            if r.edges and (best is None or r.travelTime < best[0]):
                best = (r.travelTime, st, list(r.edges))
        if best is None:
            return  # no station reachable from here: keep patrolling, try at the next junction
        _, st, edges = best
        self._route_edges = None  # a long route: every edge follows the recording
        c.vehicle.setRoute(PATROL_ID, edges)
        self._set_plan([self.road.index[e] for e in edges])
        c.vehicle.setParkingAreaStop(PATROL_ID, st.id, duration=1e7)
        self.mode = Mode.REFUEL_TRIP

    def _reroute_from_dead_end(self, road: str) -> bool:
        c = self._conn
        self._sync_speeds(None)  # routing reads every edge's speed
        for target in self.scenario.patrol.start_edges:
            r = c.simulation.findRoute(road, target, vType=self.scenario.patrol.vtype)
            if r.edges:
                self._route_edges = None
                c.vehicle.setRoute(PATROL_ID, list(r.edges))
                self._set_plan([self.road.index[e] for e in r.edges])
                return True
        return False

    def _reinsert_candidates(self, n: int = 4, min_length_m: float = 20.0) -> list[str]:
        """The current edge and the next ones ahead, long enough to insert a car on.

        (An edge shorter than a car is left in the first step: the patrol would
        arrive at once and be lost again.)
        """
        out: list[str] = []
        seen = {self.cur}
        queue = deque([self.cur])
        while queue and len(out) < n:
            j = queue.popleft()
            if self.road.length[j] >= min_length_m:
                out.append(self.road.ids[j])
            for k in self.road.succ[j]:
                if k not in seen:
                    seen.add(k)
                    queue.append(k)
        return out or [self.road.ids[self.cur]]

    def _reinsert(self, acct: StepAccount) -> bool | None:
        """SUMO removed the patrol (teleport to route end, collision): put it back.

        Returns whether a decision is due, or None when it could not be re-inserted.
        """
        self.stats["reinsertions"] += 1
        candidates = self._reinsert_candidates()
        self.mode = Mode.DRIVE
        for cand in candidates:
            try:
                if PATROL_ID in self._conn.vehicle.getIDList():
                    self._conn.vehicle.remove(PATROL_ID)
                self._insert_patrol(cand)
            except (RuntimeError, self.backend.exception):
                continue
            self.cur = self.road.index[cand]
            self._enter_edge(self.cur, acct)
            self.scan = False
            return self._decision_due_on_entry()
        self.stats["lost"] = True
        return None

    # ----------------------------------------------------------- observation
    def _hour(self) -> int:
        return min(int((self.t - self.t0) // 3600), len(self.risk_hours) - 1)

    def _observe(self) -> dict[str, np.ndarray]:
        rng = self.np_random
        hod = (self.t / 3600.0) % 24.0
        res = self._conn.vehicle.getSubscriptionResults(PATROL_ID)
        speed = float(res.get(tc.VAR_SPEED, 0.0)) if res else 0.0
        tel = self.telemetry.read(
            rng, edge=self.cur, hour_of_day=hod, fuel_frac=self.fuel_l / self.tank_l,
            speed=speed, scan=self.scan,
        )  # fmt: skip
        gamma = float(tel[0])
        mask = self._mask = self.action_masks()
        if self.cfg.obs_mode in ("local", "reach"):
            vec = self._local_features(gamma, rng)
            tod = 2 * np.pi * hod / 24.0
            progress = (self.t - self.t0) / max(self.t_end - self.t0, 1.0)
            obs = np.concatenate([vec, tel, [np.sin(tod), np.cos(tod), progress]])
            if self._reach is not None:
                obs = np.concatenate([obs, self._reach_features()])
        else:
            obs = self._paper_features(gamma, rng, tel)
        obs = np.clip(obs, -1.0, OBS_HIGH).astype(np.float32)
        return {"observation": obs, "action_mask": mask.astype(np.int8)}

    def _local_features(self, gamma: float, rng: np.random.Generator) -> np.ndarray:
        """Per slot: valid, risk ahead, idleness, expected travel time (all ~[0, 1])."""
        risk_h = self.risk_hours[self._hour()]  # float32: the features' arithmetic stays float32
        scale = self.risk_scale
        cap = self.cfg.reward.idle_cap_s
        noise_sd = self.cfg.telemetry.gnss_risk_noise * (1.0 - gamma)
        travel_time = self._conn.edge.getTraveltime
        self._sync_speeds(self.road.succ[self.cur])  # replay: the exits' travel times
        succ, ids, last, t = self.road.succ, self.road.ids, self.idle.last, self.t
        rows = [[0.0, 0.0, 0.0, 0.0] for _ in range(self.K + 1)]
        for s, j in enumerate(succ[self.cur]):
            beyond = succ[j]
            ahead = risk_h[j] + (0.5 * float(max([risk_h[k] for k in beyond])) if beyond else 0.0)
            tt = travel_time(ids[j])
            rows[s] = [1.0, ahead / scale, min((t - last[j]) / cap, 1.0), min(tt / 120.0, 5.0)]
        rows[self.K] = [
            1.0,
            risk_h[self.cur] / scale,
            min(self.cur_entry_idle / cap, 1.0),
            self.cfg.dwell_s / 120.0,
        ]
        feats = np.array(rows, dtype=np.float32)
        if noise_sd > 0:
            feats[:, 1] = np.maximum(
                feats[:, 1] + rng.normal(0, noise_sd, self.K + 1) * feats[:, 0], 0
            )
        return feats.reshape(-1)

    def _reach_features(self) -> np.ndarray:
        """Per exit slot (zero-padded to K): the best unwatched risk per second beyond it."""
        assert self._reach is not None
        exits = self.road.succ[self.cur]
        out = np.zeros(self.K, dtype=np.float32)
        out[: len(exits)] = self._reach(
            exits, self.travel_times_now(), self.edge_risk_now(), self.idleness_now()
        )
        return out

    def _paper_features(
        self, gamma: float, rng: np.random.Generator, tel: np.ndarray
    ) -> np.ndarray:
        """One-hot coming junction, zone risk vector ρ_t, telemetry η_t (the study's state)."""
        node = int(self.road.to_node[self.cur])
        if rng.random() > gamma:  # GNSS error: the agent believes it is at a neighbouring junction
            nbrs = self.road.succ[self.cur]
            if nbrs:
                node = int(self.road.to_node[nbrs[int(rng.integers(len(nbrs)))]])
        onehot = np.zeros(len(self.road.node_ids), dtype=np.float32)
        onehot[node] = 1.0
        zr = self.zone_hours[self._hour()] / self.zone_scale
        noise_sd = self.cfg.telemetry.gnss_risk_noise * (1.0 - gamma)
        if noise_sd > 0:
            zr = np.maximum(zr + rng.normal(0, noise_sd, zr.shape), 0)
        return np.concatenate([onehot, zr.astype(np.float32), tel])

    def _info(self, acct: StepAccount, elapsed: float, *, invalid: bool) -> dict[str, Any]:
        return {
            "elapsed_s": elapsed,
            "sim_time": self.t,
            "edge": self.road.ids[self.cur],
            "action_mask": self._mask,
            "invalid_action": invalid,
            "fuel_l": self.fuel_l,
            "covered": acct.covered,
            "intercepted": acct.intercepted,
            "ran_dry": acct.ran_dry,
        }

    # ---------------------------------------------- queries (baseline policies)
    def current_edge(self) -> int:
        return self.cur

    def exits(self) -> list[int]:
        """Edge indices of the exits of the coming junction, in slot order."""
        return self.road.succ[self.cur]

    def edge_risk_now(self) -> np.ndarray:
        return self.risk_hours[self._hour()]

    def edge_risk_shift_mean(self) -> np.ndarray:
        return self.risk_hours.mean(axis=0)

    def edge_risk_by_hour(self) -> tuple[float, np.ndarray]:
        """(the shift's start, [H, E] every edge's risk in each hour of the shift): what
        only a planner that knows the shift in advance may read (agents.oracle)."""
        return self.t0, self.risk_hours

    def sim_time(self) -> float:
        return self.t

    def shift_end(self) -> float:
        return self.t_end

    @property
    def reward_weights(self) -> RewardWeights:
        return self.cfg.reward

    def idleness_now(self) -> np.ndarray:
        return self.t - self.idle.last

    def travel_times_now(self) -> np.ndarray:
        """SUMO's current travel time of every edge (s), as its routing sees the traffic."""
        self._sync_speeds(None)  # replay: every edge's recorded speed, not only the route's
        edge_api = self._conn.edge
        return np.array([edge_api.getTraveltime(e) for e in self.road.ids], dtype=float)

    # ---------------------------------------------------------------- results
    def episode_metrics(self) -> dict[str, Any]:
        """Operational metrics of the episode so far (docs/environment.md "Metrics")."""
        avg_idle, worst_idle = self.idle.summary(self.top_edges, self.t)
        s: dict[str, Any] = dict(self.stats)
        km = s["km"]
        s.update(
            date=self.date.isoformat(),
            shift=self.shift,
            start_edge=self.start_edge,
            sumo_seed=self.sumo_seed,
            sim_hours=(self.t - self.t0) / 3600.0,
            risk_covered_per_km=s["risk_covered"] / km if km > 0 else 0.0,
            idleness_top_avg_min=avg_idle / 60.0,
            idleness_top_worst_min=worst_idle / 60.0,
            incidents=int(self.incidents.n),
            intercepted=int(self.tracker.caught.sum()),
            first_hotspot_min=None if s["first_hotspot_s"] is None else s["first_hotspot_s"] / 60.0,
            ran_dry=bool(self.fuel_l <= 0.0),
        )
        del s["first_hotspot_s"]
        return s

    def edge_seconds(self) -> np.ndarray:
        """[E] seconds of the episode so far the patrol was booked on each edge.

        From each edge's entry (``visits``) to the next entry: a junction's internal
        lanes, a dwell, a refuel stop and a wait to be reinserted count to the edge the
        patrol is on; an edge crossed within one step gets 0 s. They sum to the time since
        the shift began (``sim_hours``): where the patrol spent its shift, for fairness. The
        step(s) SUMO takes to insert the patrol count to its start edge."""
        out = np.zeros(self.road.n_edges)
        if self.visits:
            times = np.fromiter((t for t, _ in self.visits), float, len(self.visits))
            times[0] = self.t0  # the first entry is booked once the insertion has stepped
            edges = np.fromiter((j for _, j in self.visits), np.int64, len(self.visits))
            np.add.at(out, edges, np.diff(np.append(times, self.t)))
        return out

    def trajectory(self) -> np.ndarray:
        """[N, 3] (sim time, x, y) in net coordinates, sampled every record_every_s."""
        return np.asarray(self._traj, dtype=float).reshape(-1, 3)

    def close(self) -> None:
        self.backend.close()
        if self._empty_routes is not None:
            self._empty_routes.unlink(missing_ok=True)
            self._empty_routes = None
        super().close()
