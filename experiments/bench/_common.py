"""The bench result contract (docs/benchmarks.md): runs/bench/<name>.json."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from experiments.runinfo import git_sha, machine_description, package_versions


@dataclass
class BenchResult:
    """Collects metrics and writes the bench JSON; ``met`` is judged per target."""

    name: str
    metrics: dict[str, dict[str, Any]] = field(default_factory=dict)

    def add(
        self,
        key: str,
        value: float,
        unit: str,
        *,
        target: str | None = None,
        repeats: list[float] | None = None,
    ) -> None:
        """``target`` like ``"<= 1.25"`` or ``">= 5"``; None for context figures."""
        entry: dict[str, Any] = {"value": value, "unit": unit, "target": target, "met": None}
        if target is not None:
            op, num = target.split()
            limit = float(num)
            entry["met"] = bool(value <= limit) if op == "<=" else bool(value >= limit)
        if repeats is not None:
            entry["repeats"] = repeats
            if len(repeats) > 1:
                entry["spread"] = [min(repeats), max(repeats)]
        self.metrics[key] = entry

    def write(self, runs_dir: str | Path) -> Path:
        out = Path(runs_dir) / "bench" / f"{self.name}.json"
        out.parent.mkdir(parents=True, exist_ok=True)
        doc = {
            "bench": self.name,
            "created": datetime.now(UTC).isoformat(timespec="seconds"),
            "git_sha": git_sha(),
            "machine": machine_description(),
            "versions": package_versions(),
            "metrics": self.metrics,
        }
        out.write_text(json.dumps(doc, indent=2))
        return out
