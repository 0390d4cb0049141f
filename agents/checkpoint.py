"""Checkpoints: written atomically, read with clear errors, refused when they don't fit.

A run folder holds ``checkpoints/frames-<N>/`` (``state.pt``: networks,
optimiser, target net, exploration and step counters, RNG states; ``buffer/``:
the replay buffer by ``ReplayBuffer.dumps``) and, at the end, ``policy.pt``
(the networks only, for evaluation). Each is written under a temporary name
and renamed into place, so a run killed while writing leaves the previous
checkpoint intact; ``checkpoints/latest`` names the newest complete one.

Every file carries the *layout* of the env it was trained on (observation
mode and size, action space and slots): evaluating it on a scenario with another layout
is refused with what differs, instead of a shape error deep inside torch.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

import torch

FORMAT = "patrol-agents-checkpoint/1"
LATEST = "latest"


class CheckpointError(ValueError):
    """A file that is not a usable patrol-agents checkpoint (or does not fit the scenario)."""


def env_layout(env: Any) -> dict[str, Any]:
    """What a network's input and output depend on, read from a PatrolEnv."""
    out = {
        "scenario": env.scenario.name,
        "obs_mode": env.cfg.obs_mode,
        "action_space": env.cfg.action_space,
        "target_scale": env.cfg.target_scale,
        "obs_dim": int(env.observation_space["observation"].shape[0]),
        "n_actions": int(env.n_actions),
        "k_slots": int(env.K),
    }
    if env.cfg.obs_mode == "paper":
        out["junctions"] = len(env.road.node_ids)
        out["zones"] = len(env.observation_fn.zone_risk.keys)
    return out


# what a layout written before the key existed meant
LAYOUT_DEFAULTS = {"action_space": "slots", "target_scale": "network"}


def layout_value(layout: dict[str, Any], key: str) -> Any:
    """A layout's ``key``; checkpoints older than the key get what they were trained with."""
    return layout.get(key, LAYOUT_DEFAULTS.get(key))


def check_layout(saved: dict[str, Any], current: dict[str, Any], *, path: str | Path) -> None:
    """Refuse a checkpoint whose observation or action layout differs from the env's."""
    keys = ("obs_mode", "action_space", "target_scale", "k_slots", "n_actions", "junctions",
            "zones", "obs_dim")  # fmt: skip
    diffs = [
        f"{k}: checkpoint {layout_value(saved, k)!r}, scenario {layout_value(current, k)!r}"
        for k in keys
        if layout_value(saved, k) != layout_value(current, k)
    ]
    if diffs:
        msg = (
            f"{path} was trained on {saved.get('scenario')!r} with another observation/action "
            f"layout than {current.get('scenario')!r} gives: " + "; ".join(diffs) + ". "
            "Evaluate it with the obs_mode, action_space, target_scale and k_slots it was trained with; a 'paper'-mode "
            "agent only runs on its own city (use obs_mode 'local' to transfer across cities)."
        )
        raise CheckpointError(msg)


def _atomic_save(obj: dict[str, Any], path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def save_checkpoint(
    run_dir: str | Path, state: dict[str, Any], *, frames: int, buffer: Any = None, keep: int = 2
) -> Path:
    """Write ``checkpoints/frames-<frames>/`` atomically and point ``latest`` at it."""
    root = Path(run_dir) / "checkpoints"
    final = root / f"frames-{frames:010d}"
    tmp = root / f".frames-{frames:010d}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    torch.save({"format": FORMAT, **state}, tmp / "state.pt")
    if buffer is not None:
        buffer.dumps(tmp / "buffer")
    shutil.rmtree(final, ignore_errors=True)
    os.replace(tmp, final)
    (root / f".{LATEST}.tmp").write_text(final.name + "\n")
    os.replace(root / f".{LATEST}.tmp", root / LATEST)
    for old in sorted(root.glob("frames-*"))[:-keep]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def save_policy(path: str | Path, state: dict[str, Any]) -> Path:
    """The networks, config and layout only (what evaluation needs), written atomically."""
    path = Path(path)
    _atomic_save({"format": FORMAT, **state}, path)
    return path


def latest_checkpoint(run_dir: str | Path) -> Path | None:
    pointer = Path(run_dir) / "checkpoints" / LATEST
    if not pointer.is_file():
        return None
    folder = pointer.parent / pointer.read_text().strip()
    return folder if (folder / "state.pt").is_file() else None


def resolve(path: str | Path) -> Path:
    """A checkpoint file from a run folder (policy.pt, else the latest), a checkpoint folder or a file."""
    p = Path(path)
    if p.is_dir():
        if (p / "policy.pt").is_file():
            return p / "policy.pt"
        if (p / "state.pt").is_file():
            return p / "state.pt"
        latest = latest_checkpoint(p)
        if latest is None:
            raise CheckpointError(f"{p}: no policy.pt and no complete checkpoint in this folder")
        return latest / "state.pt"
    if not p.is_file():
        raise CheckpointError(f"checkpoint {p} does not exist")
    return p


def load(path: str | Path) -> dict[str, Any]:
    """Read a checkpoint, or say clearly why it cannot be one."""
    p = resolve(path)
    try:
        obj = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises RuntimeError, EOFError, UnpicklingError, …
        msg = (
            f"{p} cannot be read as a checkpoint (truncated, or not written by "
            f"`patrol agents train`): {type(exc).__name__}: {str(exc).splitlines()[0][:200]}"
        )
        raise CheckpointError(msg) from None
    if not isinstance(obj, dict) or obj.get("format") != FORMAT:
        found = obj.get("format") if isinstance(obj, dict) else type(obj).__name__
        msg = f"{p} is not a patrol-agents checkpoint (format {found!r}, expected {FORMAT!r})"
        raise CheckpointError(msg)
    for key in ("algo", "config", "layout", "model"):
        if key not in obj:
            raise CheckpointError(f"{p}: checkpoint lacks {key!r}; it is incomplete")
    return obj
