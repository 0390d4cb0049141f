"""PatrolEnv: one patrol AV in SUMO traffic, choosing the next block to drive.

Semantics (formulas and details in docs/environment.md):

- A *decision* is due when the patrol enters an edge whose end junction has
  more than one exit (or when a dwell or a refuelling stop is about to end).
  ``step`` runs SUMO until the next decision — a variable-length macro step;
  ``info["elapsed_s"]`` is the simulated time it took, so agents can discount
  by γ^(Δt/τ) (semi-MDP) instead of per decision.
- Actions: ``EnvConfig.action_space`` (``patrol_sim.actions``): ``slots``,
  ``Discrete(2·(K+1))``, ``a // 2`` the slot (K exits of the coming junction
  sorted by clockwise turning angle, then the dwell slot K) and ``a % 2`` the
  scan flag; ``drive``, the exits only; ``targets``, one of the risk tour's K
  best targets, driven to its end as one macro step. ``info["action_mask"]`` /
  the ``action_mask`` observation key mark valid actions; an invalid action is
  mapped to the nearest valid one and counted, never an error.
- ``terminated``: the tank ran dry (or the patrol was lost by SUMO and could
  not be re-inserted). ``truncated``: the shift ended. These differ for
  bootstrapping: a truncated shift still has value beyond its end.
- ``reset(seed=…)`` reloads the running SUMO (``load``) with that seed: same
  seed, same episode, bit for bit.
"""

from __future__ import annotations

import datetime as dt
import tempfile
from dataclasses import replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from traci import constants as tc

from patrol_io.risk_names import table_path
from patrol_io.shifts import check_shift
from patrol_sim.actions import make_action_space
from patrol_sim.env_config import EnvConfig, traffic_mode
from patrol_sim.episode import EpisodeRecord
from patrol_sim.modes import Mode, PatrolModes
from patrol_sim.network import RoadNetwork
from patrol_sim.observations import OBS_HIGH, make_observation
from patrol_sim.patrol_vehicle import PATROL_ID, PatrolVehicle, reinsert_candidates
from patrol_sim.replay_speeds import EdgeSpeeds, ReplaySpeeds
from patrol_sim.reward import RewardWeights, StepAccount
from patrol_sim.risk import HourlyRisk
from patrol_sim.scenario import Scenario, load_scenario
from patrol_sim.sumo_backend import SumoBackend, episode_sumo_args
from patrol_sim.telemetry import GnssZone, Telemetry
from patrol_sim.traffic import SpeedReplay

__all__ = ["PATROL_ID", "EnvConfig", "Mode", "PatrolEnv"]


class PatrolEnv(PatrolModes, EpisodeRecord, gym.Env):
    """One patrol AV in SUMO traffic; its parts: the configuration (``patrol_sim.env_config``),
    the observation (``patrol_sim.observations``), the action space (``patrol_sim.actions``),
    the vehicle's control (``patrol_sim.patrol_vehicle``), the replayed speeds
    (``patrol_sim.replay_speeds``), the modes (``patrol_sim.modes``) and the episode's
    record and metrics (``patrol_sim.episode``)."""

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
        check_shift(cfg.shift)
        self.cfg = cfg
        self.traffic = traffic_mode(cfg)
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
        self.risk_tables = self._risk_tables(cfg.risk_dir)  # what the policy and reward read
        self.edge_risk = HourlyRisk.from_parquet(
            self.risk_tables["edge_risk"], "edge_id", known=self.road.index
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
        self.observation_fn = make_observation(cfg.obs_mode, self)
        self.action_fn = make_action_space(cfg.action_space, self)
        self.n_actions = self.action_fn.n
        self.dates = [dt.date.fromisoformat(d) for d in cfg.dates] if cfg.dates else sc.dates()
        self.tank_l = float(cfg.tank_l if cfg.tank_l is not None else sc.patrol.tank_l)
        self.telemetry = Telemetry(cfg.telemetry, self._gnss_ceiling(cfg.telemetry.gnss_zones))
        self.action_space = spaces.Discrete(self.n_actions)
        # the observation vector's length: the observation's and what the action space adds
        self.obs_dim = self.observation_fn.dim + self.action_fn.feature_dim
        self.observation_space = spaces.Dict(
            {
                "observation": spaces.Box(-1.0, OBS_HIGH, shape=(self.obs_dim,), dtype=np.float32),
                "action_mask": spaces.MultiBinary(self.n_actions),
            }
        )
        self.backend = SumoBackend(cfg.backend, gui=cfg.gui)
        self.speeds = (
            ReplaySpeeds(SpeedReplay.load(sc, self.road.ids, self.road.speed), self.road.ids,
                         self.road.speed)
            if self.traffic == "replay"
            else EdgeSpeeds()
        )  # fmt: skip
        self.vehicle = PatrolVehicle(
            self.road, sc.patrol, self.speeds,
            step_reach_m=sc.patrol.max_speed * float(sc.sim.get("step_length", 1.0)),
        )  # fmt: skip
        self._empty_routes: Path | None = None
        self.sumo_output: dict[str, str] | None = None  # this episode's SUMO output files
        self._episode_open = False
        handlers = {
            Mode.DRIVE: self._step_drive,
            Mode.DWELL_TRIP: self._step_dwell_trip,
            Mode.DWELLING: self._step_dwelling,
            Mode.REFUEL_TRIP: self._step_refuel_trip,
            Mode.REFUELING: self._step_refueling,
        }
        self._mode_handlers = tuple(handlers[m] for m in Mode)  # indexed by the mode's value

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
        date, shift, start_edge, sumo_seed = self._draw_episode(opts)
        epoch0 = self._begin_shift(date, shift)
        self.observation_fn.reset(epoch0, self.n_hours, self.shift_what)
        self.action_fn.reset()
        self.sumo_output = self._output_files(opts.get("episode_tag"), date, shift, sumo_seed)
        self.backend.start_or_load(self._sumo_args(sumo_seed))
        self._conn = self.backend.conn
        self.vehicle.attach(self._conn)
        self.t_end = self.speeds.begin(self._conn, shift, self.t0, self.t_end)
        self.date, self.shift, self.start_edge, self.sumo_seed = date, shift, start_edge, sumo_seed
        self._begin_record(rng, epoch0, start_edge)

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

    def _draw_episode(self, opts: dict[str, Any]) -> tuple[dt.date, str, str, int]:
        """The episode's date, shift, start edge and SUMO seed: the reset options' or drawn."""
        rng = self.np_random
        date = (
            dt.date.fromisoformat(str(opts["date"]))
            if "date" in opts
            else self.dates[int(rng.integers(len(self.dates)))]
        )
        shift = str(opts.get("shift", self.cfg.shift))
        check_shift(shift)
        starts = self.scenario.patrol.start_edges
        start_edge = (
            str(opts["start_edge"])
            if "start_edge" in opts
            else starts[int(rng.integers(len(starts)))]
        )
        if start_edge not in self.road.index:
            msg = f"start edge {start_edge!r} is not a drivable edge of {self.scenario.net}"
            raise ValueError(msg)
        return date, shift, start_edge, int(rng.integers(0, 2**31 - 1))

    def _sumo_args(self, seed: int) -> list[str]:
        args = episode_sumo_args(self.scenario, begin=self.t0, end=self.t_end + 60, seed=seed)
        if self.traffic != "micro":  # patrol-only simulation
            if self._empty_routes is None:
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

    def _insert_patrol(self, edge_id: str) -> None:
        self.vehicle.add(edge_id, attempt=self.stats["reinsertions"])
        self._last_odo = 0.0
        # run until SUMO has inserted it (a blocked lane can delay departure)
        vehicle_api = self._conn.vehicle
        waited = 0.0
        while True:
            self._sim_step()
            res = vehicle_api.getSubscriptionResults(PATROL_ID)
            if res and res[tc.VAR_ROAD_ID] == edge_id:
                self._x, self._y = res[tc.VAR_POSITION]
                return
            waited += self.step_len
            if waited > self.cfg.max_reinsert_wait_s:
                self.vehicle.remove()  # still waiting to depart: withdraw it
                msg = f"patrol could not be inserted on {edge_id!r} within {waited:.0f} s"
                raise RuntimeError(msg)

    def _sim_step(self) -> None:
        self.backend.step()
        self.t += self.step_len
        if self.t >= self.speeds.next_s:
            self.speeds.interval(self.t)

    # -------------------------------------------------------------------- step
    def action_masks(self) -> np.ndarray:
        """Valid actions as booleans (sb3-contrib / TorchRL ActionMask convention)."""
        return self.action_fn.mask()

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        if not self._episode_open:
            raise RuntimeError("call reset() before step() (the episode has ended)")
        a = int(np.asarray(action).reshape(-1)[0]) if np.ndim(action) else int(action)
        choice = self.action_fn.decode(a)
        slot, scan, invalid = choice.slot, choice.scan, choice.invalid
        if invalid:
            self.stats["invalid_actions"] += 1
        self.stats["decisions"] += 1
        t_start = self.t
        acct = StepAccount()
        try:
            self._set_scan(scan)
            if slot == self.K and not self._start_dwell():
                self.stats["invalid_actions"] += 1  # too close to the junction to stop: drive on
                invalid = True
                slot = 0
            if slot != self.K:
                self._drive_to(self.road.succ[self.cur][slot])
            due: bool | None = False
        except self.backend.exception:
            if self.vehicle.present():
                raise
            due = self._reinsert(acct)  # SUMO removed the patrol since the last decision
        terminated, truncated = self._until_decision(due, acct)
        # a macro-action drives on through the junctions on its way (actions.targets)
        while not (terminated or truncated) and (nxt := self.action_fn.follow()) is not None:
            try:
                self._drive_to(self.road.succ[self.cur][nxt])
                due = False
            except self.backend.exception:
                if self.vehicle.present():
                    raise
                due = self._reinsert(acct)
            terminated, truncated = self._until_decision(due, acct)
        acct.hours = (self.t - t_start) / 3600.0
        reward = acct.reward(self.cfg.reward)
        self.stats["reward"] += float(reward)
        obs = self._observe()
        info = self._info(acct, self.t - t_start, invalid=invalid)
        info["mapped_action"] = self.action_fn.encode(slot, scan)
        if terminated or truncated:
            self._episode_open = False
            info["episode"] = self._end_episode()
        return obs, float(reward), terminated, truncated, info

    # ------------------------------------------------------------- simulation
    def _until_decision(self, due: bool | None, acct: StepAccount) -> tuple[bool, bool]:
        """(terminated, truncated) once the next decision is due (``due``: it is already;
        None: the patrol is lost)."""
        if due is None:
            return True, False
        if due:
            return False, False
        return self._advance(acct)

    def _advance(self, acct: StepAccount) -> tuple[bool, bool]:
        """Run SUMO until a decision is due; return (terminated, truncated).

        Each SUMO step reads the patrol's subscription once and books what every
        mode shares (teleports, fuel, odometer, position, interceptions); then the
        handler of the current :class:`Mode` decides whether the macro step ends.
        """
        sim_step = self.backend.step
        vehicle, simulation = self._conn.vehicle, self._conn.simulation
        speeds, patrol = self.speeds, self.vehicle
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
            if t >= speeds.next_s:
                speeds.interval(t)
            res = vehicle.getSubscriptionResults(PATROL_ID)
            sim_res = simulation.getSubscriptionResults()
            if PATROL_ID in sim_res.get(TELEPORTED, ()):
                stats["teleports"] += 1
                patrol.teleported = True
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

    def _reinsert(self, acct: StepAccount) -> bool | None:
        """SUMO removed the patrol (teleport to route end, collision): put it back.

        Returns whether a decision is due, or None when it could not be re-inserted.
        """
        self.stats["reinsertions"] += 1
        candidates = reinsert_candidates(self.road, self.cur)
        self.mode = Mode.DRIVE
        for cand in candidates:
            try:
                if self.vehicle.present():
                    self.vehicle.remove()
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
    def _observe(self) -> dict[str, np.ndarray]:
        rng = self.np_random
        hod = (self.t / 3600.0) % 24.0
        res = self._conn.vehicle.getSubscriptionResults(PATROL_ID)
        speed = float(res.get(tc.VAR_SPEED, 0.0)) if res else 0.0
        tel = self.telemetry.read(
            rng, edge=self.cur, hour_of_day=hod, fuel_frac=self.fuel_l / self.tank_l,
            speed=speed, scan=self.scan,
        )  # fmt: skip
        self.action_fn.at_decision()
        mask = self._mask = self.action_masks()
        obs = self.observation_fn(float(tel[0]), rng, tel, hod)
        if self.action_fn.feature_dim:
            obs = np.concatenate([obs, self.action_fn.features()])
        obs = np.clip(obs, -1.0, OBS_HIGH).astype(np.float32)
        return {"observation": obs, "action_mask": mask.astype(np.int8)}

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
        return self.risk_hours[self.hour_index()]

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

    def exit_travel_times(self) -> list[float]:
        """SUMO's current travel time (s) of each exit of the coming junction, in slot order."""
        exits = self.road.succ[self.cur]
        self.speeds.sync(exits)  # replay: the exits' recorded speeds
        travel_time, ids = self._conn.edge.getTraveltime, self.road.ids
        return [travel_time(ids[j]) for j in exits]

    def travel_times_now(self) -> np.ndarray:
        """SUMO's current travel time of every edge (s), as its routing sees the traffic."""
        self.speeds.sync(None)  # replay: every edge's recorded speed, not only the route's
        ids = self.road.ids
        return np.fromiter(map(self._conn.edge.getTraveltime, ids), dtype=float, count=len(ids))

    def _risk_tables(self, folder: str | None) -> dict[str, Path]:
        """The risk tables of ``folder`` (``<kind>.parquet``), or the scenario's own (None)."""
        if folder is None:
            return dict(self.scenario.risk)
        return {k: table_path(folder, k) for k in ("edge_risk", "zone_risk")}

    def close(self) -> None:
        self.backend.close()
        if self._empty_routes is not None:
            self._empty_routes.unlink(missing_ok=True)
            self._empty_routes = None
        super().close()
