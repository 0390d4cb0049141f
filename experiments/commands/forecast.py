"""`patrol forecast train | evaluate | export`: the ST-GCN, the leaderboard, risk tables."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

MODEL_NAMES = (
    "stgcn",
    "stgcn_blend",  # ablation: the ST-GCN's learned baseline blend without the network
    "long_term",
    "last_4_weeks",
    "hour_of_week",
    "kde",
    "prospective",
    "mohler",
)


def _add_data_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--city", choices=["dc", "seattle"], default="dc")
    p.add_argument("--data-dir", default=None, help="real data (default $PATROL_DATA_DIR)")
    p.add_argument("--h3-res", type=int, default=8, help="H3 resolution of the zones")
    p.add_argument("--runs-dir", default="runs")
    p.add_argument("--target", choices=["severity", "counts"], default="severity")


def _add_train_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--epochs", type=int, default=80, help="the study's default: 80")
    p.add_argument("--lr", type=float, default=1e-3, help="the study's default: 1e-3")
    p.add_argument("--patience", type=int, default=15, help="early stopping; 0 = off")
    p.add_argument("--samples-per-epoch", type=int, default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--loss", choices=["poisson", "negbin"], default="poisson")
    p.add_argument("--graph-conv", choices=["cheb", "first_order"], default="cheb")
    p.add_argument(
        "--early-stopping",
        choices=["loss", "pai5"],
        default="loss",
        help="validation criterion: Poisson NLL, or PAI at 5 %% of area",
    )


def register(verbs: argparse._SubParsersAction) -> None:
    p = verbs.add_parser("train", help="train the ST-GCN on a city's training months")
    _add_data_args(p)
    _add_train_args(p)
    p.add_argument("--out", default=None, help="run folder (default runs/forecast/<city>-stgcn)")
    p.set_defaults(func=_train)

    p = verbs.add_parser(
        "evaluate", help="rolling-origin evaluation of every model: leaderboard and plots"
    )
    _add_data_args(p)
    _add_train_args(p)
    p.add_argument(
        "--models",
        nargs="*",
        choices=MODEL_NAMES,
        default=[m for m in MODEL_NAMES if m != "stgcn_blend"],
    )
    p.add_argument("--checkpoint", default=None, help="use this trained ST-GCN (no training)")
    p.add_argument("--scenario", default=None, help="built scenario for road-length PAI")
    p.add_argument("--build-dir", default=None)
    p.add_argument("--out", default=None, help="run folder (default runs/forecast/<city>-eval)")
    p.set_defaults(func=_evaluate)

    p = verbs.add_parser("export", help="zone_risk and edge_risk tables from any model")
    p.add_argument("--scenario", required=True, help="built scenario name (or folder)")
    p.add_argument("--build-dir", default=None)
    p.add_argument("--tensor", required=True, help="HourlyTensor .npz on the scenario's zones")
    p.add_argument("--incidents", default=None, help="incidents.parquet (KDE at point level)")
    p.add_argument(
        "--model", choices=[m for m in MODEL_NAMES if m != "stgcn_blend"], default="hour_of_week"
    )
    p.add_argument("--checkpoint", default=None, help="ST-GCN checkpoint (for --model stgcn)")
    p.add_argument("--start", default=None, help="first date (default: the scenario's window)")
    p.add_argument("--end", default=None, help="last date, inclusive")
    p.add_argument("--fit-start", default=None, help="first training date (default: tensor start)")
    p.add_argument("--target", choices=["severity", "counts"], default="severity")
    p.add_argument("--out", default=None, help="folder (default: the scenario's risk/ folder)")
    p.set_defaults(func=_export)


def _train_config(args: argparse.Namespace) -> Any:
    from forecasting.train import TrainConfig

    return TrainConfig(
        epochs=args.epochs,
        lr=args.lr,
        patience=args.patience or None,
        samples_per_epoch=args.samples_per_epoch,
        seed=args.seed,
        loss=args.loss,
        target=args.target,
        early_stopping=args.early_stopping,
    )


def _stgcn(args: argparse.Namespace) -> Any:
    from forecasting.train import STGCNForecaster

    return STGCNForecaster(
        target=args.target, model={"graph_conv": args.graph_conv}, train=_train_config(args)
    )


def _city(args: argparse.Namespace) -> tuple[Any, Any, Path]:
    from experiments.paths import data_dir
    from forecasting.evaluate import load_city

    root = data_dir(args.data_dir, required=True)
    assert root is not None
    cache = Path(args.runs_dir) / "forecast" / "cache"
    tensor, incidents = load_city(args.city, data_dir=root, h3_res=args.h3_res, cache_dir=cache)
    return tensor, incidents, root


def _train(args: argparse.Namespace) -> int:
    from experiments.runinfo import write_run_info
    from forecasting.baselines import history_view
    from forecasting.evaluate import SPLITS, local_index

    tensor, _, root = _city(args)
    split = SPLITS[args.city]
    a, s = local_index(tensor, split["fit_start"]), local_index(tensor, split["test_start"])
    model = _stgcn(args)
    model.fit(history_view(tensor, s, start=a))
    out = Path(args.out or Path(args.runs_dir) / "forecast" / f"{args.city}-stgcn")
    ck = model.save(out / "stgcn.pt")
    write_run_info(
        out,
        config={"city": args.city, "h3_res": args.h3_res, **split, **model.describe()},
        seed=args.seed,
        inputs=[root / f for f in _crime_files(args.city)],
    )
    h = model.history
    print(
        f"trained {len(h.val_loss)} epochs in {h.seconds:.0f} s (best epoch {h.best_epoch}, "
        f"validation loss {min(h.val_loss, default=float('nan')):.4f}); wrote {ck}"
    )
    return 0


def _crime_files(city: str) -> list[str]:
    from forecasting.evaluate import CRIME_FILES

    return CRIME_FILES[city]


def _models(args: argparse.Namespace) -> list[Any]:
    from forecasting.baselines import Frozen
    from forecasting.evaluate import baseline_models
    from forecasting.train import STGCNForecaster

    chosen: list[Any] = []
    for m in baseline_models(target=args.target):
        if m.name in args.models:
            chosen.append(m)
    if "stgcn_blend" in args.models:
        blend = STGCNForecaster(
            target=args.target,
            model={"graph_conv": args.graph_conv, "network": False},
            train=_train_config(args),
        )
        blend.name = "stgcn_blend"
        chosen.append(blend)
    if "stgcn" in args.models:
        if args.checkpoint:
            chosen.append(Frozen(STGCNForecaster.load(args.checkpoint)))
        else:
            chosen.append(_stgcn(args))
    return chosen


def _evaluate(args: argparse.Namespace) -> int:
    from experiments.paths import resolve_scenario
    from experiments.runinfo import write_run_info
    from forecasting.evaluate import (
        SPLITS,
        edge_evaluation,
        plot_curves,
        plot_sample_day,
        rolling_forecasts,
        score,
        write_leaderboard,
        write_summary,
    )

    tensor, incidents, root = _city(args)
    split = SPLITS[args.city]
    out = Path(args.out or Path(args.runs_dir) / "forecast" / f"{args.city}-eval")
    models = _models(args)
    print(f"{args.city}: {tensor.n_zones} zones, test {split['test_start']} .. {split['test_end']}")
    rf = rolling_forecasts(models, tensor, incidents=incidents, target=args.target, **split)
    edge = None
    if args.scenario:
        sdir = resolve_scenario(args.scenario, args.build_dir)
        edge = edge_evaluation(sdir, tensor, incidents, rf, target=args.target)
    board, shifts = score(rf, area_km2=_areas(tensor), edge_eval=edge)
    paths = write_leaderboard(board, shifts, out)
    paths.append(plot_curves(rf, _areas(tensor), out))
    show = [m for m in ("stgcn", "kde", "mohler") if m in rf.pred][:3] or list(rf.pred)[:2]
    paths.append(plot_sample_day(rf, tensor, out, models=show))
    paths.append(
        write_summary(board, rf, out, city=args.city, h3_res=args.h3_res, zones=tensor.n_zones)
    )
    for m in models:
        if m.name == "stgcn" and hasattr(m, "save"):
            paths.append(m.save(out / "stgcn.pt"))
    write_run_info(
        out,
        config={"city": args.city, "h3_res": args.h3_res, "models": args.models, **split},
        seed=args.seed,
        inputs=[root / f for f in _crime_files(args.city)]
        + ([args.checkpoint] if args.checkpoint else []),
    )
    cols = ["model", "mae", "poisson_deviance", "hit_rate@5%", "pai@1%", "pai@5%", "pai@10%"]
    print(board[[c for c in cols if c in board]].to_string(index=False))
    summary = json.loads((out / "summary.json").read_text())
    if "best_baseline" in summary:
        print(
            f"ST-GCN PAI@5% / best baseline ({summary['best_baseline']}): "
            f"{summary['stgcn_pai@5%_vs_best_baseline']:.3f}"
        )
    for p in paths:
        print(f"wrote {p}")
    return 0


def _areas(tensor: Any) -> Any:
    from forecasting.baselines import zone_areas_km2

    return zone_areas_km2(tensor)


def _export(args: argparse.Namespace) -> int:
    import pandas as pd

    from experiments.paths import resolve_scenario
    from experiments.runinfo import write_run_info
    from forecasting.baselines import history_view
    from forecasting.evaluate import baseline_models, local_index
    from forecasting.export import export_risk
    from forecasting.pipeline import read_scenario
    from forecasting.tensors import HourlyTensor
    from forecasting.train import STGCNForecaster
    from sumo_nets.zone_polys import refresh_zone_polygons

    sdir = resolve_scenario(args.scenario, args.build_dir)
    spec = read_scenario(sdir)
    window = spec.get("date_window") or {}
    start = str(args.start or window.get("start", ""))
    end = str(args.end or window.get("end", ""))
    if not start or not end:
        msg = f"{sdir}/scenario.yaml has no date_window: pass --start and --end"
        raise ValueError(msg)
    risk = spec.get("risk") or {}
    edge_zone = sdir / str(risk.get("edge_zone", "risk/edge_zone.parquet"))
    tensor = HourlyTensor.load(args.tensor)
    incidents = pd.read_parquet(args.incidents) if args.incidents else None
    if args.model == "stgcn":
        if not args.checkpoint:
            msg = "--model stgcn needs --checkpoint (train one with `patrol forecast train`)"
            raise ValueError(msg)
        model: Any = STGCNForecaster.load(args.checkpoint)
    else:
        model = next(m for m in baseline_models(target=args.target) if m.name == args.model)
        a = local_index(tensor, args.fit_start) if args.fit_start else 0
        model.fit(history_view(tensor, local_index(tensor, start), start=a), incidents=incidents)
    out = Path(args.out) if args.out else edge_zone.parent
    paths = export_risk(
        model,
        tensor,
        start=start,
        end=end,
        edge_zone=edge_zone,
        out_dir=out,
        extra={"scenario": str(sdir), "tensor": str(args.tensor)},
    )
    write_run_info(
        out / "forecast_export_run",
        config={"scenario": str(sdir), "model": args.model, "start": start, "end": end},
        seed=None,
        inputs=[args.tensor, edge_zone] + ([args.checkpoint] if args.checkpoint else []),
    )
    polys = refresh_zone_polygons(sdir, written=paths["zone_risk"])
    for p in paths.values():
        print(f"wrote {p}")
    if polys["written"]:
        print(f"wrote {polys['path']} ({polys['zones']} zones filled by their mean risk)")
    return 0
