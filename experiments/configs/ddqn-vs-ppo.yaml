# Double DQN vs PPO (the study's Fig. 4, §6), A2C beside them (for the study's A3C:
# docs/agents.md), with the paired t-test on the same saved evaluation shifts.
title: "Double DQN vs PPO (A2C beside them): held-out reward and the paired t-test"
analysis: compare
algos: [ddqn, ppo, a2c]
heuristics: [risk-tour, idleness, greedy, fixed-loop, random]
compare: ["ppo:ddqn", "a2c:ddqn", "ppo:a2c"]
obs_mode: local
shift: EVENING
holdout_days: 7
claims:
  - claim: "PPO's held-out reward is higher than Double DQN's"
    study: "t(9) = 18.27, p < 1e-4, PPO higher"
    check: {better: ppo, worse: ddqn}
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
notes:
  - "the study's t(9) pairs 10 shifts; the paper budget pairs 20 saved shifts (df 19)"
