"""What a training run tells as it goes: CSV logs, TensorBoard when installed, a progress bar.

``updates.csv`` has one row every ``log_every_updates`` gradient updates
(loss, ε or entropy, gradient norm), ``episodes.csv`` one row per finished
training shift (its reward and operational metrics). A resumed run first cuts
both back to its checkpoint, so the logs read as one uninterrupted run.
"""

from __future__ import annotations

import csv
import time
from pathlib import Path
from typing import Any

from tqdm import tqdm

EPISODE_LOG_COLUMNS = [
    "episode", "worker", "frames", "updates", "wall_s", "date", "reward", "risk_covered",
    "intercepted", "incidents", "idleness_top_worst_min", "km", "decisions", "dwells", "scans",
    "sim_hours",
]  # fmt: skip


class _Csv:
    def __init__(
        self, path: Path, columns: list[str] | None, *, keep_until: tuple[str, int] | None
    ):
        self.path = path
        self.columns = columns
        if keep_until is not None and path.exists():
            key, limit = keep_until
            with path.open(newline="") as fh:
                rows = [r for r in csv.DictReader(fh) if int(float(r[key])) <= limit]
            if rows:
                self.columns = list(rows[0])
            self._rewrite(rows)
        elif path.exists():
            path.unlink()

    def _rewrite(self, rows: list[dict[str, Any]]) -> None:
        with self.path.open("w", newline="") as fh:
            if self.columns:
                w = csv.DictWriter(fh, fieldnames=self.columns, extrasaction="ignore")
                w.writeheader()
                w.writerows(rows)

    def write(self, row: dict[str, Any]) -> None:
        new = not self.path.exists() or self.path.stat().st_size == 0
        if self.columns is None:
            self.columns = list(row)
        with self.path.open("a", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=self.columns, extrasaction="ignore")
            if new:
                w.writeheader()
            w.writerow(row)


class RunLog:
    def __init__(
        self,
        run_dir: Path,
        *,
        total: int,
        unit: str,
        done: int = 0,
        resume_at: dict[str, int] | None = None,
        tensorboard: bool = True,
        progress: bool = True,
    ) -> None:
        self.t0 = time.perf_counter()
        run_dir.mkdir(parents=True, exist_ok=True)
        r = resume_at or {}
        self.updates = _Csv(
            run_dir / "updates.csv",
            None,
            keep_until=("update", r["updates"]) if resume_at else None,
        )
        self.episodes = _Csv(
            run_dir / "episodes.csv",
            EPISODE_LOG_COLUMNS,
            keep_until=("episode", r["episodes"] - 1) if resume_at else None,
        )
        self.tb = None
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:  # tensorboard not installed: CSV only
                pass
            else:
                self.tb = SummaryWriter(str(run_dir / "tensorboard"))
        self.bar = tqdm(total=total, initial=done, unit=unit, disable=not progress, smoothing=0.1)
        self._frames0 = r.get("frames", 0)
        self.last_reward: float | None = None

    def wall_s(self) -> float:
        return time.perf_counter() - self.t0

    def update(self, update: int, frames: int, **scalars: float) -> None:
        self.updates.write({"update": update, "frames": frames, **scalars})
        if self.tb is not None:
            for k, v in scalars.items():
                self.tb.add_scalar(f"train/{k}", v, frames)

    def episode(self, row: dict[str, Any]) -> None:
        self.episodes.write({**row, "wall_s": round(self.wall_s(), 2)})
        self.last_reward = float(row["reward"])
        if self.tb is not None:
            self.tb.add_scalar("episode/reward", row["reward"], row["frames"])

    def progress(self, n: int, frames: int) -> None:
        fps = (frames - self._frames0) / max(self.wall_s(), 1e-9)
        post = {"fps": f"{fps:.0f}"}
        if self.last_reward is not None:
            post["reward"] = f"{self.last_reward:.1f}"
        self.bar.set_postfix(post, refresh=False)
        self.bar.update(n)

    def close(self) -> None:
        self.bar.close()
        if self.tb is not None:
            self.tb.close()
