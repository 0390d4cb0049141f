# Double DQN (van Hasselt et al. 2016) with the study's Table 3 defaults. Every key is a field of
# agents.config.DQNConfig; override from the command line: `--set optim.lr=1e-3`.
algo: ddqn
seed: 0
env:
  scenario: synthetic
  obs_mode: local
  shift: EVENING
  k_slots: 6
  holdout_days: 7            # the window's last 7 dates are for evaluation only
  traffic: replay            # recorded traffic (fast; `patrol nets traffic`); micro | replay | none
  incidents: auto
collector:
  workers: 1
  total_shifts: 100          # the study's budget: 100 training shifts per run
  total_frames: null
semi_mdp:
  enabled: true              # discount γ^(Δt/τ) per macro step; false: γ per decision
  tau_s: 60.0
loss:
  gamma: 0.99
  double_dqn: true           # the one line that makes it Double DQN
  loss_function: smooth_l1
  target_update: hard        # hard | soft
  hard_update_every: 500     # gradient updates between target copies
  soft_tau: 0.005
buffer:
  size: 50000
  batch_size: 32
  learning_starts: 1000
exploration:
  eps_start: 1.0
  eps_end: 0.1
  anneal_frames: 5000
optim:
  lr: 2.5e-4
  max_grad_norm: 10.0
  utd: 0.25                  # update-to-data ratio: one gradient update per 4 decisions
model:
  hidden: [128, 64]
warm_start:                  # demonstrations first (docs/agents.md, "Warm starts")
  source: none               # none | risk-tour
  shifts: 10                 # training shifts the demonstrator drives
  pretrain_steps: 2000       # gradient steps on the demonstrations alone, before RL
  margin: 0.8                # large-margin loss (DQfD)
  demo_share: 0.25           # share of each RL batch drawn from the demonstrations
logger:
  log_every_updates: 10
  checkpoint_every_frames: 20000
  keep_checkpoints: 2
  tensorboard: true
  progress: true
