"""The patrol vehicle's names in SUMO, shared by the network builders, the scenario loader and the env.

SUMO's vClass ``authority`` is its class for police vehicles; networks keep
the edges it may drive, and the patrol vType of every scenario has it.
"""

from __future__ import annotations

PATROL_VCLASS = "authority"
PATROL_VTYPE = "patrol_av"  # the vType id in patrol.add.xml
