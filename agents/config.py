"""Training configuration: typed dataclasses, one YAML per algorithm, command-line overrides.

The YAML files in ``agents/configs/`` hold every hyperparameter, grouped by
concern (env, collector, semi_mdp, loss, buffer, exploration, optim, model,
logger) as in TorchRL's sota-implementations. ``load_config("ddqn",
overrides=["optim.lr=1e-3"])`` reads the algorithm's YAML, applies dotted
overrides (values parsed as YAML scalars, never evaluated) and checks every
key and type against the dataclasses, so a typo is an error naming the key.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

CONFIG_DIR = Path(__file__).resolve().parent / "configs"
TRAFFIC_MODES = ("micro", "replay", "none")
ACTION_SPACES = ("slots", "drive", "targets")
TARGET_SCALES = ("network", "decision")  # patrol_sim.actions.targets
DEMO_SOURCES = ("none", "risk-tour")


class ConfigError(ValueError):
    """A training configuration that cannot be used (unknown key, wrong type, bad value)."""


@dataclass
class EnvSection:
    """Which city, which shifts, which observation; training dates exclude the held-out ones."""

    scenario: str = "synthetic"
    """built scenario name (build/scenarios/<name>) or folder"""
    obs_mode: str = "local"
    """local (city-agnostic), reach (local + what each exit leads to) or paper (the study's
    one-hot + zone risk)"""
    action_space: str = "slots"
    """slots (exits × scan, plus dwell), drive (exits only) or targets (one of the risk
    tour's K best targets, driven as one semi-MDP step): docs/environment.md"""
    target_scale: str = "network"
    """targets: each target's risk and score over the network's risk scale (network) or over
    the decision's best target's (decision: the same range on every city)"""
    shift: str = "EVENING"
    k_slots: int = 6
    holdout_days: int = 7
    """the last days of the scenario's date window, kept for evaluation only"""
    traffic: str = "replay"
    """micro (full SUMO traffic, slow), replay (its recorded edge speeds, fast; record them
    with `patrol nets traffic`) or none (empty roads); evaluation runs in micro"""
    incidents: str = "auto"
    telemetry_noise: float = 1.0
    """every telemetry channel's noise × this (``TelemetryConfig.scaled``): 1 is the study's
    telemetry; the noise experiment also trains at its higher levels"""

    def __post_init__(self) -> None:
        if self.telemetry_noise < 0:
            msg = f"env.telemetry_noise must be a factor of at least 0, not {self.telemetry_noise}"
            raise ConfigError(msg)
        if self.traffic not in TRAFFIC_MODES:
            msg = f"env.traffic must be one of {list(TRAFFIC_MODES)}, not {self.traffic!r}"
            raise ConfigError(msg)
        if self.target_scale not in TARGET_SCALES:
            msg = (
                f"env.target_scale must be one of {list(TARGET_SCALES)}, not {self.target_scale!r}"
            )
            raise ConfigError(msg)
        if self.action_space not in ACTION_SPACES:
            msg = (
                f"env.action_space must be one of {list(ACTION_SPACES)}, not {self.action_space!r}"
            )
            raise ConfigError(msg)


@dataclass
class CollectorSection:
    """How much experience and from how many worker processes."""

    workers: int = 1
    """ProcessVectorEnv workers, each stepping its own SUMO freely (no lockstep)"""
    total_shifts: int = 100
    """training budget in shifts (episodes), the study's unit"""
    total_frames: int | None = None
    """stop after this many decisions instead (tests, benches); None: total_shifts decides"""


@dataclass
class SemiMDPSection:
    """Discount by simulated time: γ^(Δt/τ) per macro step instead of γ per decision."""

    enabled: bool = True
    tau_s: float = 60.0
    """seconds of simulated time that one factor γ stands for"""


@dataclass
class LoggerSection:
    log_every_updates: int = 10
    checkpoint_every_frames: int = 20_000
    """a checkpoint at the first shift end after every this many decisions"""
    keep_checkpoints: int = 2
    tensorboard: bool = True
    """also write TensorBoard scalars when the tensorboard package is installed"""
    progress: bool = True


@dataclass
class DQNLossSection:
    gamma: float = 0.99
    double_dqn: bool = False
    loss_function: str = "smooth_l1"
    target_update: str = "hard"
    """hard (copy every hard_update_every updates) or soft (Polyak, soft_tau)"""
    hard_update_every: int = 500
    soft_tau: float = 0.005


@dataclass
class BufferSection:
    size: int = 50_000
    batch_size: int = 32
    learning_starts: int = 1_000


@dataclass
class ExplorationSection:
    eps_start: float = 1.0
    eps_end: float = 0.1
    anneal_frames: int = 5_000


@dataclass
class DQNOptimSection:
    lr: float = 2.5e-4
    max_grad_norm: float = 10.0
    utd: float = 0.25
    """update-to-data ratio: gradient updates per decision (0.25: one every 4 decisions,
    the study's setting; 2: two per decision)"""

    def __post_init__(self) -> None:
        if not self.utd > 0:
            raise ConfigError(f"optim.utd must be > 0 (updates per decision), not {self.utd!r}")


@dataclass
class MLPSection:
    hidden: list[int] = field(default_factory=lambda: [128, 64])
    layer_norm: bool = False
    dropout: float = 0.0


@dataclass
class PGLossSection:
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_epsilon: float = 0.2
    entropy_coef: float = 0.01
    critic_coef: float = 0.5
    normalize_advantage: bool = True


@dataclass
class PGOptimSection:
    lr: float = 3e-4
    max_grad_norm: float = 0.5
    frames_per_batch: int = 512
    """decisions collected (over all workers) before each update"""
    epochs: int = 10
    minibatch_size: int = 64


@dataclass
class WarmStartSection:
    """Start from demonstrations (agents.demonstrations): DQfD for DQN, behaviour cloning for
    PPO and A2C, then RL; ``source: none`` (the default) trains exactly as without it."""

    source: str = "none"
    """none, or the demonstrator: risk-tour"""
    shifts: int = 10
    """training shifts the demonstrator drives (its own seed stream, never held-out dates)"""
    pretrain_steps: int = 2_000
    """gradient steps on the demonstrations alone, before RL (then ``imitation.pt``)"""
    margin: float = 0.8
    """DQN: the large-margin loss's margin l(a_E, a) for a ≠ a_E (Hester et al. 2018)"""
    demo_share: float = 0.25
    """DQN: the share of each RL batch drawn from the demonstrations"""

    def __post_init__(self) -> None:
        if self.source not in DEMO_SOURCES:
            msg = f"warm_start.source must be one of {list(DEMO_SOURCES)}, not {self.source!r}"
            raise ConfigError(msg)
        if not 0 <= self.demo_share < 1:
            raise ConfigError(f"warm_start.demo_share must be in [0, 1), not {self.demo_share!r}")
        if self.source != "none" and self.shifts < 1:
            raise ConfigError(f"warm_start.shifts must be >= 1, not {self.shifts!r}")


@dataclass
class TrainConfig:
    algo: str = ""
    seed: int = 0
    env: EnvSection = field(default_factory=EnvSection)
    collector: CollectorSection = field(default_factory=CollectorSection)
    semi_mdp: SemiMDPSection = field(default_factory=SemiMDPSection)
    logger: LoggerSection = field(default_factory=LoggerSection)
    warm_start: WarmStartSection = field(default_factory=WarmStartSection)


@dataclass
class DQNConfig(TrainConfig):
    """DQN and Double DQN (the study's Table 3 defaults)."""

    loss: DQNLossSection = field(default_factory=DQNLossSection)
    buffer: BufferSection = field(default_factory=BufferSection)
    exploration: ExplorationSection = field(default_factory=ExplorationSection)
    optim: DQNOptimSection = field(default_factory=DQNOptimSection)
    model: MLPSection = field(default_factory=MLPSection)


@dataclass
class ActorCriticConfig(TrainConfig):
    """PPO and A2C: one actor-critic (shared trunk, two heads, LayerNorm, dropout)."""

    loss: PGLossSection = field(default_factory=PGLossSection)
    optim: PGOptimSection = field(default_factory=PGOptimSection)
    model: MLPSection = field(
        default_factory=lambda: MLPSection(hidden=[128, 64], layer_norm=True, dropout=0.1)
    )


CONFIG_CLASSES: dict[str, type[TrainConfig]] = {
    "dqn": DQNConfig,
    "ddqn": DQNConfig,
    "ppo": ActorCriticConfig,
    "a2c": ActorCriticConfig,
}


def check_algo(algo: str) -> str:
    if algo not in CONFIG_CLASSES:
        msg = f"unknown algorithm {algo!r}; choose from {sorted(CONFIG_CLASSES)}"
        raise ConfigError(msg)
    return algo


def load_config(
    algo: str, *, path: str | Path | None = None, overrides: list[str] | None = None
) -> TrainConfig:
    """The algorithm's YAML (or ``path``) with ``key.sub=value`` overrides applied."""
    check_algo(algo)
    path = Path(path) if path else CONFIG_DIR / f"{algo}.yaml"
    if not path.is_file():
        raise ConfigError(f"config file {path} does not exist")
    raw = yaml.safe_load(path.read_text()) or {}
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a mapping of sections, got {type(raw).__name__}")
    for item in overrides or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"override {item!r} is not KEY=VALUE (e.g. optim.lr=1e-3)")
        node = raw
        *parents, leaf = key.split(".")
        for p in parents:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override {item!r}: {p!r} is not a section")
        node[leaf] = yaml.safe_load(value)
    raw.setdefault("algo", algo)
    if raw["algo"] != algo:
        raise ConfigError(f"{path} is a config for {raw['algo']!r}, not {algo!r}")
    return from_dict(CONFIG_CLASSES[algo], raw, where=str(path))


def config_from_dict(raw: dict[str, Any]) -> TrainConfig:
    """Rebuild a config saved by ``dataclasses.asdict`` (checkpoints, run folders)."""
    algo = check_algo(str(raw.get("algo", "")))
    env = raw.get("env")
    if isinstance(env, dict) and "background_traffic" in env:  # saved before env.traffic
        env = {k: v for k, v in env.items() if k != "background_traffic"}
        env.setdefault("traffic", "micro" if raw["env"]["background_traffic"] else "none")
        raw = {**raw, "env": env}
    optim = raw.get("optim")
    if isinstance(optim, dict) and "train_every" in optim:  # saved before optim.utd
        optim = {k: v for k, v in optim.items() if k != "train_every"}
        optim.setdefault("utd", 1.0 / raw["optim"]["train_every"])
        raw = {**raw, "optim": optim}
    return from_dict(CONFIG_CLASSES[algo], raw, where="saved config")


def update_to_data(cfg: TrainConfig) -> float:
    """Gradient updates per decision collected: DQN's ``optim.utd``; PPO's and A2C's
    epochs × minibatches per batch ÷ the batch's decisions."""
    if isinstance(cfg, DQNConfig):
        return cfg.optim.utd
    assert isinstance(cfg, ActorCriticConfig)
    o = cfg.optim
    return o.epochs * math.ceil(o.frames_per_batch / o.minibatch_size) / o.frames_per_batch


def from_dict(cls: type, raw: dict[str, Any], *, where: str, prefix: str = "") -> Any:
    """Build dataclass ``cls`` from a mapping, refusing unknown keys and wrong types."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(raw) - names)
    if unknown:
        msg = f"{where}: unknown key(s) {[prefix + k for k in unknown]}; known: {sorted(names)}"
        raise ConfigError(msg)
    kwargs = {}
    for name, value in raw.items():
        kwargs[name] = _coerce(hints[name], value, where=where, key=prefix + name)
    return cls(**kwargs)


def _coerce(hint: Any, value: Any, *, where: str, key: str) -> Any:
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: {key} must be a section (mapping), got {value!r}")
        return from_dict(hint, value, where=where, prefix=key + ".")
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(hint)
        if value is None and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return _coerce(inner, value, where=where, key=key)
    if origin is list:
        (inner,) = typing.get_args(hint)
        if not isinstance(value, list):
            raise ConfigError(f"{where}: {key} must be a list, got {value!r}")
        return [_coerce(inner, v, where=where, key=key) for v in value]
    if hint is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if hint in (int, float, str, bool) and not (
        isinstance(value, hint) and not (hint is int and isinstance(value, bool))
    ):
        msg = f"{where}: {key} must be {hint.__name__}, got {value!r}"
        raise ConfigError(msg)
    return value
