# Train on one city, evaluate on the other with no retraining (the study's Table 4).
# The local observation is city-agnostic (direction slots, k_slots = 6 on both cities), so a
# checkpoint of one city drives the other; a layout that does not fit is refused by name.
title: "Cross-city transfer: retention per algorithm, both ways"
analysis: cross-city
algos: [ddqn, ppo]
heuristics: [risk-tour, idleness, greedy, fixed-loop, random]
obs_mode: local
shift: EVENING
holdout_days: 7
claims:
  - claim: "Double DQN trained on DC keeps most of its margin on Seattle"
    study: "86.3 %"
    check: {algo: ddqn, retention: 0.863, from: dc-downtown, to: seattle-downtown}
  - claim: "PPO trained on DC keeps most of its margin on Seattle"
    study: "91.2 %"
    check: {algo: ppo, retention: 0.912, from: dc-downtown, to: seattle-downtown}
budgets:
  quick:                     # one city: the transfer needs two (the paper budget)
    seeds: 2
    shifts: 1
    episodes: 2
    cities:
      synthetic: {train: none, eval: none}
  medium:                    # a first real-city result on both cities one session on 2 cores finishes
    seeds: 3
    shifts: 25
    episodes: 10
    cities:
      seattle-downtown: {train: replay, eval: replay, incidents: data/seattle/incidents.parquet}
      dc-downtown: {train: replay, eval: replay, incidents: data/dc/incidents.parquet}
    notes:
      - "both cities are trained and evaluated in replay (recorded edge speeds): the report gives replay's measured fidelity"
  paper:
    seeds: 10
    shifts: 100
    episodes: 20
    cities:
      seattle-downtown: {train: replay, eval: micro, incidents: data/seattle/incidents.parquet}
      dc-downtown: {train: replay, eval: replay, incidents: data/dc/incidents.parquet}
    notes:
      - "dc-downtown is evaluated in replay (recorded edge speeds), not micro: a DC shift in micro takes over an hour; the report gives replay's measured fidelity"
notes:
  - "native and transferred agents drive the same saved shifts of each city in the same traffic mode"
