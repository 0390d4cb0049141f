"""Where the real data is: ``--data-dir``, else ``$PATROL_DATA_DIR``, else ``../shared/data`` (docs/data.md)."""

from __future__ import annotations

import os
from pathlib import Path

ENV_VAR = "PATROL_DATA_DIR"
REPO_ROOT = Path(__file__).resolve().parent.parent


def resolve_data_dir(
    explicit: str | os.PathLike[str] | None = None, *, required: bool = False
) -> Path | None:
    """The data folder by that rule (``../shared/data`` from the working or the repository
    folder); None when it does not exist, or an error naming what to do if ``required``."""
    if explicit:
        path = Path(explicit)
    elif os.environ.get(ENV_VAR):
        path = Path(os.environ[ENV_VAR])
    else:
        candidates = [Path.cwd().parent / "shared" / "data", REPO_ROOT.parent / "shared" / "data"]
        path = next((c for c in candidates if c.is_dir()), candidates[0])
    if not path.is_dir():
        if required:
            msg = (
                f"data directory {path} does not exist: pass --data-dir, set "
                f"{ENV_VAR}, or fetch the public sources with `patrol data download`"
            )
            raise FileNotFoundError(msg)
        return None
    return path.resolve()
