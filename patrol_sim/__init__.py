"""patrol_sim: the SUMO side — scenarios, the patrol environment, telemetry, reward, risk.

Importing it registers the Gymnasium ids:

- ``PatrolTestbed/Patrol-v0``: ``gym.make("PatrolTestbed/Patrol-v0", scenario=PATH)``
  (local observations, libsumo);
- ``PatrolTestbed/PatrolPaper-v0``: the study's observation (one-hot junction,
  zone risk vector, telemetry).

Episodes end by themselves (the shift's end truncates), so no TimeLimit wraps them.
"""

from gymnasium.envs.registration import register, registry

for _id, _kwargs in (
    ("PatrolTestbed/Patrol-v0", {"obs_mode": "local"}),
    ("PatrolTestbed/PatrolPaper-v0", {"obs_mode": "paper"}),
):
    if _id not in registry:
        register(id=_id, entry_point="patrol_sim.env:PatrolEnv", kwargs=_kwargs)
