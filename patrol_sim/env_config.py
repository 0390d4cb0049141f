"""PatrolEnv's configuration: every setting an experiment may change, with the study's defaults."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from patrol_sim.reward import RewardWeights
from patrol_sim.telemetry import GnssZone, TelemetryConfig

TRAFFIC_MODES = ("micro", "replay", "none")


@dataclass
class EnvConfig:
    """Everything an experiment may set; defaults give the study's setting."""

    shift: str = "EVENING"
    dates: list[str] | None = None  # YYYY-MM-DD; default: the scenario's date window
    obs_mode: str = "local"  # local | reach (local + what each exit leads to) | paper
    # slots (exits × scan, plus dwell) | drive (exits only) | targets (the risk tour's K best)
    action_space: str = "slots"
    # targets: each target's unwatched risk and score over the network's risk scale (network:
    # ρ99·I_cap) or over the decision's best target's (decision: scale-free across cities)
    target_scale: str = "network"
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


def traffic_mode(cfg: EnvConfig) -> str:
    """The traffic mode the settings ask for (``background_traffic=False`` is ``none``)."""
    if cfg.traffic not in TRAFFIC_MODES:
        msg = f"traffic must be 'micro', 'replay' or 'none', not {cfg.traffic!r}"
        raise ValueError(msg)
    if not cfg.background_traffic:
        if cfg.traffic == "replay":
            msg = "background_traffic=False means traffic='none'; it contradicts traffic='replay'"
            raise ValueError(msg)
        return "none"
    return cfg.traffic
