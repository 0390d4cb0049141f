# Where every learner and heuristic spends its shift, zone by zone, against where crime is:
# the Gini policing index over DC's 2022 wards and Seattle's precincts and MCPP areas (the
# synthetic city: its own risk zones), with Lorenz curves, and the patrol share minus the
# crime share in the low-income zones (DC: ACS median household income by block group;
# Seattle: the Race & Social Equity Index by tract). experiments/study_fairness.py.
title: "Fairness: the Gini policing index and the low-income gap per policy"
analysis: fairness
algos: [dqn, ddqn, ppo, a2c]
heuristics: [risk-tour, idleness, greedy, fixed-loop, random]
obs_mode: local
shift: EVENING
holdout_days: 7
# The study gives two sets of numbers for its "Gini policing index" (docs/experiments.md,
# "Fairness"): 0.26 / 0.19 reads as the Lorenz of patrol against crime (0: patrol follows
# crime), 0.8729 / 0.8720 as the plain Gini of patrol time across the net's edges.
claims:
  - claim: "DDQN's Gini policing index is 0.26"
    study: "GPI 0.26 (DDQN)"
    check: {measure: gpi_lorenz, algo: ddqn, value: 0.26}
  - claim: "PPO's Gini policing index is 0.19"
    study: "GPI 0.19 (PPO)"
    check: {measure: gpi_lorenz, algo: ppo, value: 0.19}
  - claim: "DDQN's Gini policing index is 0.8729"
    study: "GPI 0.8729 (DDQN)"
    check: {measure: gini_edges, algo: ddqn, value: 0.8729}
  - claim: "PPO's Gini policing index is 0.8720"
    study: "GPI 0.8720 (PPO)"
    check: {measure: gini_edges, algo: ppo, value: 0.8720}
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
