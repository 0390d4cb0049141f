# transfer-targets with scale-free target features (docs/agents.md, "Transfer"): each target's
# unwatched risk and score over the decision's best target's instead of over the network's
# risk scale (`env.target_scale=decision`). On the network scale Seattle's best targets reach
# 3–4× the synthetic city's largest values, and the synthetic-trained learner keeps 53 % of
# Seattle's margin over random; this measures whether a learner that sees the same range on
# every city travels there (goal: retention ≥ 0.9).
title: "Transfer with scale-free target features: Double DQN in targets, each target over the decision's best"
analysis: cross-city
algos: [ddqn]
heuristics: [risk-tour, idleness, random]
obs_mode: local
set: [env.action_space=targets, env.target_scale=decision]
shift: EVENING
holdout_days: 7
budgets:
  quick:                     # one city: a smoke run of the pipeline (the transfer needs two)
    seeds: 1
    shifts: 1
    episodes: 2
    cities:
      synthetic: {train: none, eval: none}
  medium:                    # the direction that failed on the network scale, and back
    seeds: 3
    shifts: 25
    episodes: 10
    cities:
      synthetic: {train: replay, eval: replay}
      seattle-downtown: {train: replay, eval: replay, incidents: data/seattle/incidents.parquet}
    notes:
      - "both cities are trained and evaluated in replay (recorded edge speeds): the report gives replay's measured fidelity"
  paper:
    seeds: 10
    shifts: 100
    episodes: 20
    cities:
      synthetic: {train: replay, eval: micro}
      seattle-downtown: {train: replay, eval: micro, incidents: data/seattle/incidents.parquet}
      dc-downtown: {train: replay, eval: replay, incidents: data/dc/incidents.parquet}
    notes:
      - "dc-downtown is evaluated in replay (recorded edge speeds), not micro: a DC shift in micro takes over an hour; the report gives replay's measured fidelity"
notes:
  - "native and transferred agents drive the same saved shifts of each city in the same traffic mode"
