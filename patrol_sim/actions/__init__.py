"""Action spaces: what an agent chooses at a decision, one module each.

``EnvConfig.action_space`` names one of :data:`ACTION_SPACES`; the env makes it
once (``make_action_space(name, env)``). Each gives the size of
``Discrete(n)``, the mask of valid actions at the coming junction, and turns
an action into what the patrol does next (:class:`Choice`). A new action
space is one new module and one line here.
"""

from __future__ import annotations

from typing import Any

from patrol_sim.actions.base import ActionSpace, Choice
from patrol_sim.actions.drive import DriveActions
from patrol_sim.actions.slots import SlotActions
from patrol_sim.actions.targets import TargetActions

ACTION_SPACES: dict[str, type[ActionSpace]] = {
    "slots": SlotActions,
    "drive": DriveActions,
    "targets": TargetActions,
}

__all__ = ["ACTION_SPACES", "ActionSpace", "Choice", "make_action_space"]


def make_action_space(name: str, env: Any) -> ActionSpace:
    if name not in ACTION_SPACES:
        raise ValueError(f"action_space must be one of {list(ACTION_SPACES)}, not {name!r}")
    return ACTION_SPACES[name](env)
