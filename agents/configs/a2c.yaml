# A2C (Mnih et al. 2016), the synchronous form of A3C, on the same actor-critic as PPO:
# shared trunk (LayerNorm, dropout), masked policy head, value head. Every key is
# a field of agents.config.ActorCriticConfig; override with `--set optim.lr=1e-4`.
algo: a2c
seed: 0
env:
  scenario: synthetic
  obs_mode: local
  shift: EVENING
  k_slots: 6
  holdout_days: 7
  traffic: replay            # recorded traffic (fast; `patrol nets traffic`); micro | replay | none
  incidents: auto
collector:
  workers: 1
  total_shifts: 100
  total_frames: null
semi_mdp:
  enabled: true              # GAE with γ^(Δt/τ) per macro step
  tau_s: 60.0
loss:
  gamma: 0.99
  gae_lambda: 0.95
  clip_epsilon: 0.2          # unused by A2C
  entropy_coef: 0.01
  critic_coef: 0.5
  normalize_advantage: true
optim:
  lr: 7.0e-4
  max_grad_norm: 0.5
  frames_per_batch: 64       # n-step rollouts: one gradient step each
  epochs: 1
  minibatch_size: 64
model:
  hidden: [128, 64]
  layer_norm: true
  dropout: 0.1
warm_start:                  # demonstrations first (docs/agents.md, "Warm starts")
  source: none               # none | risk-tour
  shifts: 10                 # training shifts the demonstrator drives
  pretrain_steps: 2000       # gradient steps on the demonstrations alone, before RL
logger:
  log_every_updates: 1
  checkpoint_every_frames: 20000
  keep_checkpoints: 2
  tensorboard: true
  progress: true
