"""The data an evaluation runs on: a city's incidents (ingested or raw) and its zone × hour
tensor over a split the user chooses, cached by what it is built from."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from forecasting.evaluation.evaluate import EvaluationError
from forecasting.space.tensors import HourlyTensor

MAX_CATEGORIES = 8
INCIDENT_COLUMNS = ["incident_id", "time", "lat", "lon", "severity", "offense_group"]


@dataclass(frozen=True)
class Split:
    """Fit on local dates [fit_start, test_start), test on [test_start, test_end) (end exclusive)."""

    fit_start: str
    test_start: str
    test_end: str

    def as_dict(self) -> dict[str, str]:
        return {
            "fit_start": self.fit_start,
            "test_start": self.test_start,
            "test_end": self.test_end,
        }


def read_city_incidents(
    city: str, inputs: Sequence[str | Path], *, data_dir: str | Path | None = None
) -> pd.DataFrame:
    """The incidents of ``inputs``: ingested Parquet files as they are, raw files ingested here."""
    from forecasting.incidents.ingest import ingest
    from forecasting.pipeline import read_incidents

    paths = [Path(p) for p in inputs]
    if paths and all(p.suffix == ".parquet" for p in paths):
        frames = [read_incidents(p) for p in paths]
        missing = [str(p) for p, f in zip(paths, frames, strict=True) if "offense_group" not in f]
        if missing:
            msg = f"{missing[0]}: no offense_group column; make it with `patrol data ingest`"
            raise EvaluationError(msg)
        return pd.concat([f[INCIDENT_COLUMNS] for f in frames], ignore_index=True)
    return ingest(city, paths, data_dir=data_dir).incidents.select(INCIDENT_COLUMNS).to_pandas()


def _cache_key(city: str, inputs: Sequence[str | Path], h3_res: int, split: Split) -> str:
    """Names the cached tensor after everything it is built from (files by size and mtime)."""
    files = []
    for p in sorted(Path(i).resolve() for i in inputs):
        st = p.stat()
        files.append([str(p), st.st_size, st.st_mtime_ns])
    doc = {"city": city, "h3_res": h3_res, "split": split.as_dict(), "files": files}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:12]


def load_city(
    city: str,
    inputs: Sequence[str | Path],
    *,
    split: Split,
    data_dir: str | Path,
    h3_res: int = 8,
    cache_dir: str | Path | None = None,
) -> tuple[HourlyTensor, pd.DataFrame]:
    """The city's zone × hour tensor (H3 over its outline) over the split, and its incidents.

    ``inputs`` are ingested Parquet files or raw crime files (ingested with the
    boundary files of ``data_dir``); built with the project's own stages
    (``forecasting.incidents.ingest`` → ``forecasting.pipeline.zones_for`` →
    ``build_hourly_tensor``) and cached under ``cache_dir`` when given.
    """
    from forecasting.incidents.ingest import CITY_TIMEZONES

    if city not in CITY_TIMEZONES:
        msg = f"unknown city {city!r}: choose one of {sorted(CITY_TIMEZONES)}"
        raise EvaluationError(msg)
    missing = [str(f) for f in inputs if not Path(f).exists()]
    if missing:
        msg = f"incident files for {city} not found: {missing[:3]}"
        raise FileNotFoundError(msg)
    cache = None
    if cache_dir is not None:
        cache = Path(cache_dir) / f"{city}-h3r{h3_res}-{_cache_key(city, inputs, h3_res, split)}"
        if (cache.with_suffix(".npz")).is_file() and (cache.with_suffix(".parquet")).is_file():
            return HourlyTensor.load(cache.with_suffix(".npz")), pd.read_parquet(
                cache.with_suffix(".parquet")
            )
    from forecasting.pipeline import zones_for
    from forecasting.space.build_tensors import build_hourly_tensor

    incidents = read_city_incidents(city, inputs, data_dir=data_dir)
    # category arrays are [T, Z] each: keep the main offense groups, pool the rest
    top = incidents["offense_group"].value_counts().index[:MAX_CATEGORIES]
    incidents["offense_group"] = incidents["offense_group"].where(
        incidents["offense_group"].isin(top), "other"
    )
    tz = CITY_TIMEZONES[city]
    zones = zones_for(city=city, level="h3", h3_res=h3_res, data_dir=data_dir)
    tensor = build_hourly_tensor(
        incidents,
        zones,
        start=pd.Timestamp(split.fit_start, tz=tz),
        end=pd.Timestamp(split.test_end, tz=tz),
        timezone=tz,
    )
    tensor.hours = tensor.hours.as_unit("ns")  # HourlyTensor.save stores asi8 as nanoseconds
    if cache is not None:
        cache.parent.mkdir(parents=True, exist_ok=True)
        tensor.save(cache.with_suffix(".npz"))
        incidents.to_parquet(cache.with_suffix(".parquet"))
    return tensor, incidents
