"""Mapping a file's header onto a source's canonical fields, with errors that name columns."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from forecasting.incidents.ingest._errors import SchemaMismatchError


def norm_name(name: str) -> str:
    """Header names compared without case, spaces, underscores or punctuation."""
    return re.sub(r"[^0-9a-z]", "", name.lower())


@dataclass(frozen=True)
class SourceSchema:
    """Canonical field -> accepted header names, and which fields are required.

    ``one_of`` lists groups of which at least one field must be present
    (e.g. WGS84 coordinates or state-plane ones).
    """

    name: str
    aliases: dict[str, tuple[str, ...]]
    required: tuple[str, ...]
    one_of: tuple[tuple[str, ...], ...] = ()
    refuse: dict[str, str] | None = None  # header -> why such a file is not this source

    def resolve(self, path: Path, columns: list[str]) -> dict[str, str]:
        """canonical field -> the file's column name; raise naming what is missing."""
        by_norm = {norm_name(c): c for c in columns}
        for header, why in (self.refuse or {}).items():
            if norm_name(header) in by_norm:
                msg = f"{path}: column {header!r} found: {why}"
                raise SchemaMismatchError(msg)
        found: dict[str, str] = {}
        for field, names in self.aliases.items():
            for n in names:
                if norm_name(n) in by_norm:
                    found[field] = by_norm[norm_name(n)]
                    break
        problems = [
            f"no column for {f!r} (accepted names: {list(self.aliases[f])})"
            for f in self.required
            if f not in found
        ]
        for group in self.one_of:
            if not any(all(f in found for f in pair.split("+")) for pair in group):
                alts = " or ".join(
                    "/".join(self.aliases[f][0] for f in pair.split("+")) for pair in group
                )
                problems.append(f"no coordinate columns: need {alts}")
        if problems:
            msg = (
                f"{path}: columns do not match the {self.name} schema: "
                + "; ".join(problems)
                + f". The file has columns {columns}."
            )
            raise SchemaMismatchError(msg)
        return found
