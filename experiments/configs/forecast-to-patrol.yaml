# Does a better forecast make a better patrol? The risk tour and the learners on the same
# saved held-out shifts, each steered by one source's risk: the ST-GCN, long-term counts, the
# hour-of-week average, uniform risk and an oracle (a KDE of each held-out shift's own
# incidents); scored on the shifts' real incidents intercepted and on the risk covered as the
# oracle measures it. No published patrol study reports it. docs/experiments.md.
title: "Forecast to patrol: interceptions and oracle-scored risk per risk source"
analysis: forecast-to-patrol
algos: [ddqn, ppo]           # trained once in the shared sweep; the best one is steered
heuristics: [risk-tour, idleness, greedy, fixed-loop, random]   # the shared sweep's
obs_mode: local
shift: EVENING
holdout_days: 7
forecast:
  sources: [uniform, hour_of_week, long_term, stgcn, oracle]
  steer: [risk-tour, greedy]  # the heuristics that read risk, driven by each source
  # where each city's forecasts start their history; the incidents are the budget's
  # cities.<city>.incidents (the file the held-out shifts replay), without one the
  # scenario's Hawkes log drawn by the experiment (the synthetic city)
  cities:
    synthetic: {history_start: "2024-01-01"}
    seattle-downtown: {history_start: "2020-01-01"}
    dc-downtown: {history_start: "2024-01-01"}
claims:                      # no published study to compare with: what is measured, shown
  - claim: "The risk tour gets part of the oracle's margin over uniform risk from each forecast (oracle-scored risk covered)"
    study: "not reported by any published patrol study"
    check: {policy: risk-tour, metric: scored_risk_covered}
  - claim: "The risk tour intercepts more held-out incidents with a better forecast (share of the oracle's margin)"
    study: "not reported by any published patrol study"
    check: {policy: risk-tour, metric: intercepted}
budgets:
  quick:
    seeds: 2
    shifts: 1
    episodes: 2
    stgcn_epochs: 10         # ~35 s on the synthetic city's 50 zones
    cities:
      synthetic: {train: none, eval: none}
  small:                     # a real city in under an hour on 2 cores: a look, not a result
    seeds: 1
    shifts: 1
    episodes: 4
    stgcn_epochs: 10
    cities:
      seattle-downtown: {train: none, eval: none, incidents: data/seattle/incidents.parquet}
  medium:                    # a first real-city result on both cities one session on 2 cores finishes
    seeds: 3
    shifts: 25
    episodes: 10
    stgcn_epochs: 10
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
  - "the learners train on the scenario's own risk tables and are evaluated with each source's; the oracle knows each shift's incidents and only steers its own row and scores every row"
