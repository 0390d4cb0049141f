# Every learner and heuristic under rising telemetry noise: trained with the default telemetry
# (noise × 1), evaluated at each level, and at a budget's train_noise levels trained again at
# the level (env.telemetry_noise) and evaluated there (TelemetryConfig.scaled multiplies GNSS, visual, fuel
# and speed noise, and the risk features' noise under GNSS loss).
title: "Reward and risk covered under rising telemetry noise (trained at × 1)"
analysis: noise
algos: [dqn, ddqn, ppo, a2c]
heuristics: [risk-tour, idleness, greedy, fixed-loop, random]
noise: [1, 2, 4, 8]
obs_mode: local
shift: EVENING
holdout_days: 7
claims:
  - claim: "PPO is the most resilient to telemetry noise"
    study: "PPO degrades least"
    check: {most_resilient: ppo}
budgets:
  quick:
    seeds: 2
    shifts: 1
    episodes: 2
    noise: [1, 8]            # one noisy level: every evaluation again costs minutes
    cities:
      synthetic: {train: none, eval: none}
  medium:                    # a first real-city result on both cities one session on 2 cores finishes
    seeds: 3
    shifts: 25
    episodes: 10
    noise: [1, 4, 8]
    cities:
      seattle-downtown: {train: replay, eval: replay, incidents: data/seattle/incidents.parquet}
      dc-downtown: {train: replay, eval: replay, incidents: data/dc/incidents.parquet}
    notes:
      - "both cities are trained and evaluated in replay (recorded edge speeds): the report gives replay's measured fidelity"
  paper:
    seeds: 10
    shifts: 100
    episodes: 20
    train_noise: [8]         # every learner trained again at × 8, evaluated there
    cities:
      seattle-downtown: {train: replay, eval: micro, incidents: data/seattle/incidents.parquet}
      dc-downtown: {train: replay, eval: replay, incidents: data/dc/incidents.parquet}
    notes:
      - "dc-downtown is evaluated in replay (recorded edge speeds), not micro: a DC shift in micro takes over an hour; the report gives replay's measured fidelity"
notes:
  - "trained clean (the default telemetry) and evaluated at each level; trained at the level it is evaluated at only where the budget says (train_noise: paper, × 8)"
