"""The interface every action space has."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Choice:
    """What the patrol does after a decision."""

    slot: int  # the exit's slot at the coming junction, or the env's K: dwell
    scan: bool  # drive the next leg at scan speed
    invalid: bool  # the action was not valid here and was mapped to this one


class ActionSpace:
    """``Discrete(n)`` actions, their mask at the coming junction, and what each one does."""

    name: str
    n: int

    def __init__(self, env: Any) -> None:
        self.env = env

    def mask(self) -> np.ndarray:
        """Valid actions now, as booleans (sb3-contrib / TorchRL ActionMask convention)."""
        raise NotImplementedError

    def decode(self, action: int) -> Choice:
        """What ``action`` does; an invalid one is mapped to a valid choice, never an error."""
        raise NotImplementedError

    def encode(self, slot: int, scan: bool) -> int:
        """The action the patrol carried out (``info["mapped_action"]``)."""
        raise NotImplementedError
