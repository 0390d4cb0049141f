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
    feature_dim = 0  # what it adds to the observation (features())

    def __init__(self, env: Any) -> None:
        self.env = env

    def reset(self) -> None:
        """A new episode's shift (its risk is known)."""

    def at_decision(self) -> None:
        """A decision is due: the state the mask and the features describe."""

    def features(self) -> np.ndarray:
        """What the observation adds about this space's slots (``feature_dim`` long)."""
        return np.zeros(0, dtype=np.float32)

    def mask(self) -> np.ndarray:
        """Valid actions now, as booleans (sb3-contrib / TorchRL ActionMask convention)."""
        raise NotImplementedError

    def decode(self, action: int) -> Choice:
        """What ``action`` does; an invalid one is mapped to a valid choice, never an error."""
        raise NotImplementedError

    def encode(self, slot: int, scan: bool) -> int:
        """The action the patrol carried out (``info["mapped_action"]``)."""
        raise NotImplementedError

    def stranded(self) -> RuntimeError:
        """The error of a space that only drives, at an edge with no exit (a dead-end station)."""
        edge = self.env.road.ids[self.env.current_edge()]
        msg = (
            f"edge {edge!r} has no exit: the {self.name!r} action space cannot leave it "
            "(use 'slots', which may dwell, or give the station's edge an exit)"
        )
        return RuntimeError(msg)

    def follow(self) -> int | None:
        """A macro-action's next exit slot at a junction on its way (None: ask the agent)."""
        return None
