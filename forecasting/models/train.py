"""Training the ST-GCN: features, the loop, early stopping, checkpoints.

Features at each hour use only that hour and earlier (the target scaled,
its trailing 7- and 28-day means per zone, hour-of-day and weekday on the
unit circle); static zone features (log historical daily rates by category),
the scales and the log baseline (zone rate × hour-of-week profile) are
fitted on the training months only and frozen into the checkpoint.

Early stopping: the last ``validation_days`` of the training months are
held out; samples are drawn from the months before them; the epoch with the
lowest validation loss is kept (``patience`` epochs without improvement
stop it). Seeded: same data + config + seed ⇒ same weights.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import scipy.sparse as sp
import torch

from forecasting.evaluation.metrics import daily_ranking_scores
from forecasting.models.baselines import (
    Forecaster,
    ForecastInputError,
    future_hours,
    history_view,
    hour_of_week,
    hour_of_week_profile,
    target_array,
    zone_areas_km2,
)
from forecasting.models.configs import TrainConfig
from forecasting.models.stgcn import STGCN, STGCNConfig, graph_operator
from forecasting.space.tensors import HourlyTensor

CHECKPOINT_FORMAT = 1


@dataclass
class TrainHistory:
    train_loss: list[float] = field(default_factory=list)
    val_loss: list[float] = field(default_factory=list)
    epoch_seconds: list[float] = field(default_factory=list)
    best_epoch: int = 0
    stopped_early: bool = False

    @property
    def seconds(self) -> float:
        return float(sum(self.epoch_seconds))


# --------------------------------------------------------------------------- features

BLOCKS_PER_DAY = 4  # six-hour blocks: the hour-of-day pattern kept at a cost a CPU affords
HOURS_PER_BLOCK = 24 // BLOCKS_PER_DAY
TRAILING_DAYS = (28, 91)  # trailing windows of the recent-rate channels
HISTORY_DAYS = max(TRAILING_DAYS)
N_DYNAMIC = BLOCKS_PER_DAY + len(TRAILING_DAYS) + 2  # blocks, trailing rates, weekday sin/cos


@dataclass
class FeatureScaler:
    """Everything fitted on the training months that features need (frozen)."""

    scale_block: float
    scale_trailing: list[float]
    static: np.ndarray  # [Z, S] z-scored
    base_rate: np.ndarray  # [Z] target per hour
    profile: np.ndarray  # [168]
    static_names: list[str]

    def to_arrays(self) -> dict[str, Any]:
        return {
            "scale_block": self.scale_block,
            "scale_trailing": list(self.scale_trailing),
            "static": self.static,
            "base_rate": self.base_rate,
            "profile": self.profile,
            "static_names": list(self.static_names),
        }

    @classmethod
    def from_arrays(cls, d: dict[str, Any]) -> FeatureScaler:
        return cls(
            scale_block=float(d["scale_block"]),
            scale_trailing=[float(v) for v in d["scale_trailing"]],
            static=np.asarray(d["static"], np.float32),
            base_rate=np.asarray(d["base_rate"], np.float64),
            profile=np.asarray(d["profile"], np.float64),
            static_names=list(d["static_names"]),
        )


def _std(x: np.ndarray) -> float:
    s = float(np.std(x))
    return s if s > 1e-9 else 1.0


def cumulative(values: np.ndarray) -> np.ndarray:
    """``cs[i]`` = sum of ``values[:i]`` (float64, ``[T + 1, Z]``)."""
    cs = np.zeros((len(values) + 1, values.shape[1]), np.float64)
    np.cumsum(values, axis=0, dtype=np.float64, out=cs[1:])
    return cs


def step_features(
    cs: np.ndarray,
    weekday_of_hour: np.ndarray,
    origins: np.ndarray,
    n_steps: int,
    sc: FeatureScaler | None,
) -> np.ndarray:
    """``[B, C, n_steps, Z]`` inputs for forecasts starting at hour indices ``origins``.

    Step d covers the 24 hours ending ``24·(n_steps − 1 − d)`` hours before
    the origin; its channels are the target summed over its four six-hour
    blocks, the trailing 28- and 91-day daily rates at its end, and its weekday. Only
    hours before the origin are read. Hours before the data start count as 0.
    With ``sc`` None the raw (unscaled) blocks and rates are returned.
    """
    origins = np.asarray(origins, np.int64)
    k = np.arange(n_steps * BLOCKS_PER_DAY, -1, -1) * HOURS_PER_BLOCK  # offsets back in time
    idx = np.maximum(origins[:, None] - k[None, :], 0)  # [B, 4D + 1]
    at = cs[idx]  # [B, 4D+1, Z]
    blocks = np.diff(at, axis=1)  # [B, 4D, Z], oldest first
    b, _, z = blocks.shape
    blocks = blocks.reshape(b, n_steps, BLOCKS_PER_DAY, z)
    ends = origins[:, None] - 24 * np.arange(n_steps - 1, -1, -1)[None, :]  # [B, D]
    out = np.empty((b, N_DYNAMIC, n_steps, z), np.float32)
    blocks_t = blocks.transpose(0, 2, 1, 3)
    out[:, :BLOCKS_PER_DAY] = blocks_t if sc is None else np.log1p(blocks_t) / sc.scale_block
    for i, days in enumerate(TRAILING_DAYS):
        lo = np.maximum(ends - 24 * days, 0)
        span = np.maximum(np.maximum(ends, 0) - lo, 1)[:, :, None] / 24.0  # days available
        rate = (cs[np.maximum(ends, 0)] - cs[lo]) / span  # [B, D, Z] daily rate
        c = BLOCKS_PER_DAY + i
        out[:, c] = rate if sc is None else np.log1p(rate) / sc.scale_trailing[i]
    wd = weekday_of_hour[np.clip(ends - 1, 0, len(weekday_of_hour) - 1)]  # [B, D]
    ang = 2 * np.pi * wd / 7.0
    out[:, -2] = np.sin(ang)[:, :, None]
    out[:, -1] = np.cos(ang)[:, :, None]
    return out


def fit_scaler(train: HourlyTensor, target: str) -> FeatureScaler:
    values = target_array(train, target).astype(np.float64)
    cs = cumulative(values)
    probe = np.arange(min(TRAILING_DAYS) * 24, len(values) + 1, 24)
    if len(probe) == 0:
        probe = np.array([len(values)])
    raw = step_features(cs, np.asarray(train.hours.dayofweek), probe, 1, None)
    cols = {"target": values, "counts": train.counts.astype(np.float64)}
    cols.update(
        {f"cat:{k}": np.asarray(v, np.float64) for k, v in sorted(train.by_category.items())}
    )
    names, feats = [], []
    for name, arr in cols.items():
        f = np.log1p(24 * arr.mean(axis=0))  # log daily rate
        feats.append((f - f.mean()) / _std(f))
        names.append(name)
    rate = values.mean(axis=0)
    floor = 0.01 * float(rate.mean()) if rate.mean() > 0 else 1e-6
    return FeatureScaler(
        scale_block=_std(np.log1p(raw[:, :BLOCKS_PER_DAY])),
        scale_trailing=[
            _std(np.log1p(raw[:, BLOCKS_PER_DAY + i])) for i in range(len(TRAILING_DAYS))
        ],
        static=np.stack(feats, axis=1).astype(np.float32),
        base_rate=np.maximum(rate, floor),
        profile=hour_of_week_profile(values, train.hours),
        static_names=names,
    )


def log_profile(sc: FeatureScaler, hours: pd.DatetimeIndex) -> np.ndarray:
    """``[T]`` log of the training hour-of-week profile at ``hours``."""
    return np.log(np.maximum(sc.profile[hour_of_week(hours)], 1e-3)).astype(np.float32)


def neighbour_mean_operator(adjacency: Any) -> sp.csr_matrix:
    """Row-normalised adjacency (a zone with no neighbours keeps its own value)."""
    a = sp.csr_matrix(adjacency, dtype=np.float64)
    a = ((a + a.T) > 0).astype(np.float64)
    deg = np.asarray(a.sum(axis=1)).ravel()
    a = a + sp.diags((deg == 0).astype(np.float64))
    deg = np.asarray(a.sum(axis=1)).ravel()
    return sp.csr_matrix(sp.diags(1.0 / deg) @ a)


BASE_COMPONENTS = (
    "all history",
    "last 28 days",
    "last 91 days",
    "neighbours' history",
)


def base_components(
    cs: np.ndarray, origins: np.ndarray, sc: FeatureScaler, neighbours: sp.csr_matrix
) -> np.ndarray:
    """``[B, 4, Z]`` rates per hour at each origin, the estimators of ``BASE_COMPONENTS``.

    ``cs`` is the cumulative target of the whole history; each reads only hours
    before the origin (shorter windows at the data start). None is a rate fitted
    on the training months as a whole: a blend learned on training days would
    favour such an in-sample rate over the out-of-sample ones it meets later.
    """
    del sc  # the static rates are inputs (features), not part of the blend
    origins = np.asarray(origins, np.int64)
    out = np.empty((len(origins), len(BASE_COMPONENTS), cs.shape[1]), np.float32)
    expanding = cs[origins] / np.maximum(origins, 1)[:, None]
    out[:, 0] = expanding
    for i, days in enumerate(TRAILING_DAYS):
        lo = np.maximum(origins - 24 * days, 0)
        span = np.maximum(origins - lo, 1)[:, None].astype(np.float64)
        out[:, 1 + i] = (cs[origins] - cs[lo]) / span
    out[:, 3] = (neighbours @ expanding.T).T
    return out


# --------------------------------------------------------------------------- losses


def nll(log_rate: torch.Tensor, y: torch.Tensor, log_r: torch.Tensor | None) -> torch.Tensor:
    """Mean negative log-likelihood of ``y``: Poisson, or NB2 with dispersion r = exp(log_r).

    Poisson omits the terms constant in the rate (``full=False``); NB2 keeps the
    full log-density, so r is learned. Targets are severity-weighted (not
    integers): the densities are their continuous extensions.
    """
    if log_r is None:
        return torch.nn.functional.poisson_nll_loss(log_rate, y, log_input=True, full=False)
    nb = torch.distributions.NegativeBinomial(
        total_count=torch.exp(log_r), logits=log_rate - log_r, validate_args=False
    )
    return -nb.log_prob(y).mean()


# --------------------------------------------------------------------------- forecaster


class STGCNForecaster(Forecaster):
    """The ST-GCN behind the same ``Forecaster`` interface as the baselines."""

    name = "stgcn"

    def __init__(
        self,
        *,
        target: str = "severity",
        model: dict[str, Any] | None = None,
        train: TrainConfig | None = None,
    ) -> None:
        super().__init__(target=target)
        self.model_overrides = dict(model or {})
        self.train_config = train or TrainConfig(target=target)
        self.train_config.target = target
        self.model: STGCN | None = None
        self.scaler: FeatureScaler | None = None
        self.zone_ids: list[str] = []
        self.history = TrainHistory()
        self.log_r: torch.Tensor | None = None
        self._op_cache: tuple[int, torch.Tensor] | None = None

    # -- training
    def fit(self, train: HourlyTensor, *, incidents: pd.DataFrame | None = None) -> STGCNForecaster:
        tc = self.train_config
        torch.set_num_threads(max(1, tc.threads))
        torch.manual_seed(tc.seed)
        rng = np.random.default_rng(tc.seed)
        cfg = STGCNConfig(
            in_channels=N_DYNAMIC, static_features=0, **self.model_overrides
        )  # static count filled below
        values = target_array(train, self.target)
        hours = train.hours
        t_end = hours[-1] + pd.Timedelta(hours=1)
        split = int(np.searchsorted(hours, t_end - pd.Timedelta(days=tc.validation_days)))
        # scales, static features and the long-term rate from the months before the
        # validation split, so early stopping judges them on days they have not seen
        sc = fit_scaler(history_view(train, split), self.target)
        cfg = STGCNConfig(**{**cfg.to_dict(), "static_features": sc.static.shape[1]})
        self.scaler, self.zone_ids = sc, list(train.zone_ids)
        cs = cumulative(values)
        weekday = np.asarray(hours.dayofweek)
        y_all = torch.from_numpy(np.asarray(values, np.float32))
        lp_all = torch.from_numpy(log_profile(sc, hours))  # profile of each hour as a target
        static = torch.from_numpy(sc.static)
        op = graph_operator(train.adjacency, cfg.graph_conv)
        neighbours = neighbour_mean_operator(train.adjacency)
        lo = max(cfg.input_steps * 24, tc.warmup_days * 24)
        train_origins = np.arange(lo, split - cfg.horizon + 1)
        if tc.origin_hour is not None:
            train_origins = train_origins[np.asarray(hours.hour)[train_origins] == tc.origin_hour]
        val_origins = np.array(
            [i for i in range(max(split, lo), len(hours) - cfg.horizon + 1) if hours[i].hour == 0],
            dtype=np.int64,
        )
        if len(train_origins) == 0:
            msg = (
                f"training months too short: {len(hours)} hours leave no origins after "
                f"{tc.warmup_days} warm-up days and {tc.validation_days} validation days"
            )
            raise ForecastInputError(msg)
        model = STGCN(cfg)
        net_params = [p for n, p in model.named_parameters() if n != "mix_logits"]
        groups: list[dict[str, Any]] = [
            {"params": net_params},
            # the blend has a handful of weights: let it settle within a few epochs
            {"params": [model.mix_logits], "lr": tc.lr * tc.blend_lr_factor, "weight_decay": 0.0},
        ]
        log_r = None
        if tc.loss == "negbin":
            log_r = torch.nn.Parameter(torch.tensor(0.0))
            groups.append({"params": [log_r], "weight_decay": 0.0})
        opt = torch.optim.Adam(groups, lr=tc.lr, weight_decay=tc.weight_decay)
        ahead = torch.arange(cfg.horizon)

        def batch(origins: np.ndarray) -> tuple[torch.Tensor, ...]:
            x = torch.from_numpy(step_features(cs, weekday, origins, cfg.input_steps, sc))
            tgt = torch.from_numpy(origins)[:, None] + ahead
            comp = torch.from_numpy(base_components(cs, origins, sc, neighbours))
            return x, y_all[tgt], lp_all[tgt].unsqueeze(-1), comp

        def loss_of(out: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
            return nll(out, y, log_r)

        areas = zone_areas_km2(train)

        def validation_loss() -> float:
            """Mean NLL on the validation days, or −PAI@5 % of their daily forecasts."""
            if len(val_origins) == 0:
                return float("nan")
            model.eval()
            total, preds, actual = 0.0, [], []
            with torch.no_grad():
                for i in range(0, len(val_origins), tc.batch_size):
                    x, y, b, comp = batch(val_origins[i : i + tc.batch_size])
                    out = model(x, static, b, op, comp)
                    total += loss_of(out, y).item() * len(y)
                    preds.append(torch.exp(out).sum(dim=1).numpy())
                    actual.append(y.sum(dim=1).numpy())
            if tc.early_stopping == "pai5":
                pred_d, act_d = np.concatenate(preds), np.concatenate(actual)
                scores = daily_ranking_scores(pred_d, act_d, areas, coverages=(0.05,))
                return -scores["pai@5%"]
            return total / len(val_origins)

        hist = TrainHistory()
        best = validation_loss()
        best_state = {k: v.clone() for k, v in model.state_dict().items()}
        best_log_r = None if log_r is None else log_r.detach().clone()
        since_best = 0
        for _epoch in range(tc.epochs):
            t0 = time.perf_counter()
            model.train()
            n = tc.samples_per_epoch or len(train_origins)
            chosen = rng.choice(train_origins, size=min(n, len(train_origins)), replace=False)
            run = 0.0
            for i in range(0, len(chosen), tc.batch_size):
                x, y, b, comp = batch(np.sort(chosen[i : i + tc.batch_size]))
                opt.zero_grad()
                loss = loss_of(model(x, static, b, op, comp), y)
                loss.backward()
                opt.step()
                run += loss.item() * len(y)
            hist.train_loss.append(run / len(chosen))
            v = validation_loss()
            hist.val_loss.append(v)
            hist.epoch_seconds.append(time.perf_counter() - t0)
            if not math.isnan(v) and v < best:
                best, since_best = v, 0
                hist.best_epoch = len(hist.val_loss)
                best_state = {k: vv.clone() for k, vv in model.state_dict().items()}
                best_log_r = None if log_r is None else log_r.detach().clone()
            else:
                since_best += 1
                if tc.patience is not None and since_best >= tc.patience:
                    hist.stopped_early = True
                    break
        model.load_state_dict(best_state)
        model.eval()
        self.model, self.history, self.log_r = model, hist, best_log_r
        return self

    # -- prediction
    def _operator(self, history: HourlyTensor) -> torch.Tensor:
        assert self.model is not None
        key = id(history.adjacency)
        if self._op_cache is None or self._op_cache[0] != key:
            self._op_cache = (key, graph_operator(history.adjacency, self.model.cfg.graph_conv))
        return self._op_cache[1]

    def predict(self, history: HourlyTensor, *, horizon: int = 24) -> np.ndarray:
        if self.model is None or self.scaler is None:
            msg = "STGCNForecaster.predict called before fit or load"
            raise ForecastInputError(msg)
        if list(history.zone_ids) != self.zone_ids:
            msg = (
                "the history's zones differ from the checkpoint's "
                f"({history.n_zones} vs {len(self.zone_ids)}): use the tensor it was trained on"
            )
            raise ForecastInputError(msg)
        cfg = self.model.cfg
        need = (HISTORY_DAYS + cfg.input_steps) * 24
        values = target_array(history, self.target)[-need:]
        hours = history.hours[-need:]
        feats = step_features(
            cumulative(values),
            np.asarray(hours.dayofweek),
            np.array([len(values)]),
            cfg.input_steps,
            self.scaler,
        )
        x = torch.from_numpy(feats)
        target_hours = future_hours(history, cfg.horizon)
        lp = torch.from_numpy(log_profile(self.scaler, target_hours)).view(1, -1, 1)
        full = target_array(history, self.target)
        comp = torch.from_numpy(
            base_components(
                cumulative(full),
                np.array([len(full)]),
                self.scaler,
                neighbour_mean_operator(history.adjacency),
            )
        )
        with torch.no_grad():
            out = self.model(
                x, torch.from_numpy(self.scaler.static), lp, self._operator(history), comp
            )
        rate = torch.exp(out[0]).numpy().astype(np.float64)
        if horizon <= cfg.horizon:
            return rate[:horizon]
        pad = np.repeat(rate[-1:], horizon - cfg.horizon, axis=0)  # e.g. a 25-hour DST day
        return np.concatenate([rate, pad], axis=0)

    def describe(self) -> dict[str, Any]:
        return {
            **super().describe(),
            "model": None if self.model is None else self.model.cfg.to_dict(),
            "train": asdict(self.train_config),
            "best_epoch": self.history.best_epoch,
            "epochs_run": len(self.history.val_loss),
            "train_seconds": self.history.seconds,
        }

    # -- checkpoints
    def save(self, path: str | Path) -> Path:
        if self.model is None or self.scaler is None:
            msg = "nothing to save: fit the model first"
            raise ForecastInputError(msg)
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        torch.save(
            {
                "format": CHECKPOINT_FORMAT,
                "target": self.target,
                "model_config": self.model.cfg.to_dict(),
                "train_config": asdict(self.train_config),
                "state_dict": self.model.state_dict(),
                "log_r": None if self.log_r is None else float(self.log_r),
                "scaler": self.scaler.to_arrays(),
                "zone_ids": self.zone_ids,
                "history": asdict(self.history),
            },
            path,
        )
        return path

    @classmethod
    def load(cls, path: str | Path) -> STGCNForecaster:
        path = Path(path)
        if not path.is_file():
            msg = f"checkpoint {path} not found: train one with `patrol forecast train`"
            raise FileNotFoundError(msg)
        ck = torch.load(path, map_location="cpu", weights_only=False)
        if ck.get("format") != CHECKPOINT_FORMAT:
            msg = f"{path}: checkpoint format {ck.get('format')} is not {CHECKPOINT_FORMAT}"
            raise ForecastInputError(msg)
        tc = TrainConfig(**ck["train_config"])
        self = cls(target=ck["target"], train=tc)
        cfg = STGCNConfig(**ck["model_config"])
        self.model = STGCN(cfg)
        self.model.load_state_dict(ck["state_dict"])
        self.model.eval()
        self.scaler = FeatureScaler.from_arrays(ck["scaler"])
        self.zone_ids = list(ck["zone_ids"])
        self.history = TrainHistory(**ck["history"])
        self.log_r = None if ck["log_r"] is None else torch.tensor(ck["log_r"])
        return self
