# DQN vs Double DQN (the study's Fig. 6): reward per training shift, mean ± 95 % CI over
# independently trained seeds, and the held-out evaluation table. docs/experiments.md.
title: "DQN vs Double DQN: learning curves and held-out reward"
analysis: compare
algos: [dqn, ddqn]
heuristics: [risk-tour, idleness, greedy, fixed-loop, random]
compare: ["ddqn:dqn"]
obs_mode: local
shift: EVENING
holdout_days: 7              # the window's last 7 dates are held out for evaluation
claims:
  - claim: "Double DQN ends higher than DQN (Fig. 6)"
    study: "DDQN's curve above DQN's"
    check: {better: ddqn, worse: dqn}
budgets:
  quick:                     # minutes on a laptop: a pipeline check, not a result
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
  paper:                     # the study's budget: 100 training shifts, 10 seeds
    seeds: 10
    shifts: 100
    episodes: 20
    cities:
      seattle-downtown: {train: replay, eval: micro, incidents: data/seattle/incidents.parquet}
      # a DC shift in micro takes over an hour: DC is evaluated in replay (docs/benchmarks.md)
      dc-downtown: {train: replay, eval: replay, incidents: data/dc/incidents.parquet}
    notes:
      - "dc-downtown is evaluated in replay (recorded edge speeds), not micro: a DC shift in micro takes over an hour; the report gives replay's measured fidelity"
