"""patrol_sim: the SUMO side — scenarios, the patrol environment, telemetry, reward, risk.

Importing it registers the Gymnasium ids:

- ``PatrolTestbed/Patrol-v0``: local observations, libsumo;
- ``PatrolTestbed/PatrolPaper-v0``: the study's observation (one-hot junction,
  zone risk vector, telemetry).

``gym.make(ID)`` with no arguments drives the embedded synthetic city (found in
``build/scenarios/synthetic`` or built there on first use);
``gym.make(ID, scenario=PATH)`` any built scenario.

Episodes end by themselves (the shift's end truncates), so no TimeLimit wraps them.
"""

from gymnasium.envs.registration import register, registry

for _id, _kwargs in (
    ("PatrolTestbed/Patrol-v0", {"obs_mode": "local"}),
    ("PatrolTestbed/PatrolPaper-v0", {"obs_mode": "paper"}),
):
    if _id not in registry:
        register(id=_id, entry_point="patrol_sim.default_scenario:make_env", kwargs=_kwargs)
