# The agents table with its ablations (docs/agents.md, "Results"): Double DQN as configured
# (`slots`, `local`) and again in each variant below, beside the heuristics and `oracle-plan`
# (the planner that knows the shift's risk in advance: the bound), on the same saved shifts
# of every city. The goal it measures: a learner that beats the risk tour on reward and on
# risk covered per shift, CIs apart, intercepting no fewer incidents; and what each part buys
# (slots → drive → targets, cold → warm start, local → reach), paired over the shifts.
title: "The agents table and its ablations: action spaces, warm starts, observations, and the bound"
analysis: compare
algos: [ddqn]
heuristics: [risk-tour, idleness, greedy, fixed-loop, random, oracle-plan]
obs_mode: local
shift: EVENING
holdout_days: 7
variants:                    # each: the `set:` overrides on top of the config's; policy ddqn_<name>
  targets_warm:              # risk-tour demonstrations (DQfD), then RL; its imitation beside it
    - env.action_space=targets
    - warm_start.source=risk-tour
    - warm_start.shifts=5
    - warm_start.pretrain_steps=2000
    - warm_start.margin=0.1
    - warm_start.demo_share=0.1
    - exploration.eps_start=0.1
  targets: [env.action_space=targets]
  drive: [env.action_space=drive]
  targets_reach: [env.action_space=targets, env.obs_mode=reach]
compare:
  - "ddqn_targets_warm:risk-tour"
  - "ddqn_targets:risk-tour"
  - "oracle-plan:risk-tour"
  - "ddqn_targets_warm:ddqn_targets_warm_imitation"
  - "ddqn_targets_warm:ddqn_targets"
  - "ddqn_drive:ddqn"
  - "ddqn_targets:ddqn_drive"
  - "ddqn_targets_reach:ddqn_targets"
  - "ddqn_targets:idleness"
budgets:
  quick:                     # a pipeline check on the synthetic city, not a result
    seeds: 1
    shifts: 1
    episodes: 2
    cities:
      synthetic: {train: none, eval: none}
  medium:                    # five seeds on three networks: more than one session on 2 cores (it resumes)
    seeds: 5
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
  - "oracle-plan knows each shift's risk and travel times in advance: it is the bound, not a patrol a police force could drive"
