# Policies that travel (docs/agents.md, "Transfer"): Double DQN in the `targets` action space,
# trained on each city and evaluated on every other with no retraining. Its observation is
# scale-free where cross-city trains break on scale: the per-target features are each
# target's unwatched risk and score over the network's own risk scale, and the drive in
# minutes; slot 0 is the risk tour's choice on every network. The goal it measures:
# retention (R_transfer − R_random) ÷ (R_native − R_random) ≥ 0.9 from the synthetic city to
# seattle-downtown and from seattle-downtown to dc-downtown, and a learner that beats
# idleness on a network it never saw.
title: "Transfer in the targets action space: Double DQN trained on each city, evaluated on every other"
analysis: cross-city
algos: [ddqn]
heuristics: [risk-tour, idleness, random]
obs_mode: local
set: [env.action_space=targets]
shift: EVENING
holdout_days: 7
budgets:
  quick:                     # one city: a smoke run of the pipeline (the transfer needs two)
    seeds: 1
    shifts: 1
    episodes: 2
    cities:
      synthetic: {train: none, eval: none}
  medium:                    # three networks, one session on 2 cores
    seeds: 3
    shifts: 25
    episodes: 10
    cities:
      synthetic: {train: replay, eval: replay}
      seattle-downtown: {train: replay, eval: replay, incidents: data/seattle/incidents.parquet}
      dc-downtown: {train: replay, eval: replay, incidents: data/dc/incidents.parquet}
    notes:
      - "every city is trained and evaluated in replay (recorded edge speeds): the report gives replay's measured fidelity"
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
