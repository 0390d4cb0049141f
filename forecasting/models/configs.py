"""The ST-GCN's and its training's settings: plain dataclasses, importable without torch.

The command line builds its options and defaults from them (``patrol forecast
--help`` must not load torch); :mod:`forecasting.models.stgcn` and
:mod:`forecasting.models.train` use them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

GRAPH_CONVS = ("cheb", "first_order")


@dataclass
class STGCNConfig:
    in_channels: int  # per-hour input features
    static_features: int  # per-zone static features (broadcast over time)
    horizon: int = 24  # hours forecast
    input_steps: int = 14  # time steps of history fed in (forecasting/models/train.py: days)
    temporal_channels: int = 16  # Yu et al. use 64; 16 trains in minutes on 2 CPU cores
    spatial_channels: int = 8  # Yu et al. use 16
    kt: int = 3  # temporal kernel
    blocks: int = 2
    graph_conv: str = "cheb"  # "cheb" | "first_order"
    cheb_k: int = 3  # Chebyshev order (terms T_0 .. T_{K-1})
    dropout: float = 0.2
    residual_blocks: int = 4  # departures from the baseline per block of the horizon (24: hourly)
    base_components: int = 4  # classic rate estimators the baseline blends (train.py)
    network: bool = True  # False: the learned blend alone (the ablation of the ST-Conv blocks)

    def __post_init__(self) -> None:
        problems = []
        if self.graph_conv not in GRAPH_CONVS:
            problems.append(f"graph_conv {self.graph_conv!r} not in {GRAPH_CONVS}")
        remaining = self.input_steps - 2 * self.blocks * (self.kt - 1)
        if remaining < 1:
            problems.append(
                f"input_steps={self.input_steps} is too short for {self.blocks} blocks "
                f"with kt={self.kt}: need more than {2 * self.blocks * (self.kt - 1)}"
            )
        if not 1 <= self.residual_blocks <= self.horizon:
            problems.append(f"residual_blocks={self.residual_blocks} not in [1, {self.horizon}]")
        if self.cheb_k < 1:
            problems.append(f"cheb_k={self.cheb_k} must be >= 1")
        if problems:
            raise ValueError("STGCNConfig: " + "; ".join(problems))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


LOSSES = ("poisson", "negbin")


@dataclass
class TrainConfig:
    epochs: int = 80  # the study's default
    lr: float = 1e-3  # the study's default
    batch_size: int = 8  # ~23 steps per epoch on 185 training days
    samples_per_epoch: int | None = None  # random training origins per epoch (None: all)
    origin_hour: int | None = 0  # train on origins at this local hour, as evaluated (None: all)
    patience: int | None = 15  # epochs without validation improvement; None: run all epochs
    validation_days: int = 30
    warmup_days: int = 28  # first origins need this much history for the trailing features
    loss: str = "poisson"  # "poisson" | "negbin"
    weight_decay: float = 1e-4
    early_stopping: str = "loss"  # "loss" (validation NLL) | "pai5" (−PAI at 5 % of area)
    blend_lr_factor: float = 30.0  # learning rate of the baseline blend's weights ÷ lr
    seed: int = 0
    threads: int = 1  # 2 threads on a shared 2-core box ran 20x slower (OpenMP spinning)
    target: str = "severity"

    def __post_init__(self) -> None:
        problems = []
        if self.loss not in LOSSES:
            problems.append(f"loss {self.loss!r} not in {LOSSES}")
        if self.early_stopping not in ("loss", "pai5"):
            problems.append(f"early_stopping {self.early_stopping!r} not in ('loss', 'pai5')")
        if problems:
            raise ValueError("TrainConfig: " + "; ".join(problems))
