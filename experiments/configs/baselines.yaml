# Every learner beside every heuristic on the operational metrics of the agents table, per city.
title: "Learners and heuristics on the operational metrics, per city"
analysis: baselines
algos: [dqn, ddqn, ppo, a2c]
heuristics: [risk-tour, idleness, greedy, fixed-loop, random]
obs_mode: local
shift: EVENING
holdout_days: 7
budgets:
  quick:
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
