"""`patrol forecast train | evaluate | export`: the ST-GCN, the leaderboard, risk tables.

The work is in :mod:`forecasting.evaluation` (``city``: the data over the split;
``evaluate``: the protocol; ``leaderboard``: its outputs) and :mod:`forecasting.export`;
defaults come from ``TrainConfig`` and ``STGCNConfig``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from forecasting.models.configs import GRAPH_CONVS, LOSSES, STGCNConfig, TrainConfig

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
TRAIN = TrainConfig()


def _add_data_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--incidents",
        nargs="+",
        required=True,
        metavar="FILE_OR_DIR",
        help="incidents.parquet from `patrol data ingest`, or raw crime files / folders",
    )
    p.add_argument("--city", choices=["dc", "seattle"], required=True, help="zones and time zone")
    p.add_argument("--fit-start", required=True, help="first local date of the training months")
    p.add_argument("--test-start", required=True, help="first test date (training ends before)")
    p.add_argument("--test-end", required=True, help="end of the test months (exclusive)")
    p.add_argument("--data-dir", default=None, help="boundary files (default $PATROL_DATA_DIR)")
    p.add_argument("--h3-res", type=int, default=8, help="H3 resolution of the zones")
    p.add_argument("--runs-dir", default="runs")
    p.add_argument("--target", choices=["severity", "counts"], default=TRAIN.target)


def _add_train_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--epochs", type=int, default=TRAIN.epochs, help="the study's default: 80")
    p.add_argument("--lr", type=float, default=TRAIN.lr, help="the study's default: 1e-3")
    p.add_argument("--patience", type=int, default=TRAIN.patience, help="early stopping; 0 = off")
    p.add_argument("--samples-per-epoch", type=int, default=TRAIN.samples_per_epoch)
    p.add_argument("--seed", type=int, default=TRAIN.seed)
    p.add_argument("--loss", choices=LOSSES, default=TRAIN.loss)
    p.add_argument("--graph-conv", choices=GRAPH_CONVS, default=STGCNConfig.graph_conv)
    p.add_argument(
        "--early-stopping",
        choices=["loss", "pai5"],
        default=TRAIN.early_stopping,
        help="validation criterion: Poisson NLL, or PAI at 5 %% of area",
    )


def register(verbs: argparse._SubParsersAction) -> None:
    p = verbs.add_parser("train", help="train the ST-GCN on the months before --test-start")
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
    p.add_argument("--target", choices=["severity", "counts"], default=TRAIN.target)
    p.add_argument("--out", default=None, help="folder (default: the scenario's risk/ folder)")
    p.set_defaults(func=_export)


def _train_config(args: argparse.Namespace) -> TrainConfig:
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


def _stgcn(args: argparse.Namespace, **model: Any) -> Any:
    from forecasting.models.train import STGCNForecaster

    return STGCNForecaster(
        target=args.target,
        model={"graph_conv": args.graph_conv, **model},
        train=_train_config(args),
    )


def _city(args: argparse.Namespace) -> tuple[Any, Any, Any, list[Path]]:
    """(tensor, incidents, split, input files) of the command's --incidents and dates."""
    from experiments.paths import data_dir
    from forecasting.evaluation.city import Split, load_city
    from forecasting.incidents.ingest import expand_inputs

    files = [Path(p) for p in args.incidents]
    if not all(p.suffix == ".parquet" for p in files):
        files, _ = expand_inputs(files, city=args.city)
    split = Split(args.fit_start, args.test_start, args.test_end)
    root = data_dir(args.data_dir, required=True)
    assert root is not None  # required=True raises instead
    tensor, incidents = load_city(
        args.city,
        files,
        split=split,
        data_dir=root,
        h3_res=args.h3_res,
        cache_dir=Path(args.runs_dir) / "forecast" / "cache",
    )
    return tensor, incidents, split, files


def _train(args: argparse.Namespace) -> int:
    from experiments.runinfo import write_run_info
    from forecasting.evaluation.evaluate import training_view

    tensor, _, split, files = _city(args)
    model = _stgcn(args)
    model.fit(training_view(tensor, fit_start=split.fit_start, test_start=split.test_start))
    out = Path(args.out or Path(args.runs_dir) / "forecast" / f"{args.city}-stgcn")
    ck = model.save(out / "stgcn.pt")
    write_run_info(
        out,
        config={"city": args.city, "h3_res": args.h3_res, **split.as_dict(), **model.describe()},
        seed=args.seed,
        inputs=files,
    )
    h = model.history
    print(
        f"trained {len(h.val_loss)} epochs in {h.seconds:.0f} s (best epoch {h.best_epoch}, "
        f"validation loss {min(h.val_loss, default=float('nan')):.4f}); wrote {ck}"
    )
    return 0


def _models(args: argparse.Namespace) -> list[Any]:
    from forecasting.evaluation.evaluate import baseline_models
    from forecasting.models.baselines import Frozen
    from forecasting.models.train import STGCNForecaster

    chosen: list[Any] = [m for m in baseline_models(target=args.target) if m.name in args.models]
    if "stgcn_blend" in args.models:
        blend = _stgcn(args, network=False)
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
    from forecasting.evaluation.leaderboard import evaluate_models

    tensor, incidents, split, files = _city(args)
    out = Path(args.out or Path(args.runs_dir) / "forecast" / f"{args.city}-eval")
    print(f"{args.city}: {tensor.n_zones} zones, test {split.test_start} .. {split.test_end}")
    board, paths = evaluate_models(
        _models(args),
        tensor,
        incidents,
        split=split,
        out_dir=out,
        target=args.target,
        scenario_dir=resolve_scenario(args.scenario, args.build_dir) if args.scenario else None,
        city=args.city,
        h3_res=args.h3_res,
    )
    write_run_info(
        out,
        config={"city": args.city, "h3_res": args.h3_res, "models": args.models, **split.as_dict()},
        seed=args.seed,
        inputs=files + ([args.checkpoint] if args.checkpoint else []),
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


def _export(args: argparse.Namespace) -> int:
    import pandas as pd

    from experiments.paths import resolve_scenario
    from experiments.runinfo import write_run_info
    from forecasting.evaluation.evaluate import baseline_models
    from forecasting.export import export_risk, fit_and_export
    from forecasting.models.train import STGCNForecaster
    from forecasting.space.tensors import HourlyTensor
    from patrol_io.scenario_file import read_scenario_file, risk_table_paths
    from sumo_nets.zone_polys import refresh_zone_polygons

    sdir = resolve_scenario(args.scenario, args.build_dir)
    doc = read_scenario_file(sdir)
    window = doc.get("date_window") or {}
    start = str(args.start or window.get("start", ""))
    end = str(args.end or window.get("end", ""))
    if not start or not end:
        msg = f"{sdir}: scenario.yaml has no date_window: pass --start and --end"
        raise ValueError(msg)
    edge_zone = risk_table_paths(sdir, doc)["edge_zone"]
    tensor = HourlyTensor.load(args.tensor)
    out = Path(args.out) if args.out else edge_zone.parent
    where: dict[str, Any] = {"start": start, "end": end, "edge_zone": edge_zone, "out_dir": out}
    extra = {"scenario": str(sdir), "tensor": str(args.tensor)}
    if args.model == "stgcn":
        if not args.checkpoint:
            msg = "--model stgcn needs --checkpoint (train one with `patrol forecast train`)"
            raise ValueError(msg)
        paths = export_risk(STGCNForecaster.load(args.checkpoint), tensor, **where, extra=extra)
    else:
        model = next(m for m in baseline_models(target=args.target) if m.name == args.model)
        incidents = pd.read_parquet(args.incidents) if args.incidents else None
        paths = fit_and_export(
            model, tensor, **where, fit_start=args.fit_start, incidents=incidents, extra=extra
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
