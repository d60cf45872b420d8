# Exploratory PPO config (README "Training", what else was tried).
# Residual on rns, null-acceleration action (step 0.03), σ = 0.1, per-step rns baseline on a constant
# 150 N·m·s scale, and large batches (4000 steps × 2 envs per update) against gradient noise. 120k steps.
# python -m train --config train/configs/experiments/rate_residual_large_batch.yml --seed 1 -f runs --name rate_residual_large_batch --eval-freq 8000 --save-freq 0
SpaceManipulator-v0:
  action_mode: null_accel
  batch_size: 500
  bc_warmstart: 0
  clip_range: 0.2
  ent_coef: 0.0
  env_kwargs: {}
  gae_lambda: 0.95
  gamma: 0.995
  learning_rate: 0.0001
  n_envs: 2
  n_epochs: 5
  n_steps: 4000
  n_timesteps: 120000
  normalize:
    clip_obs: 10.0
    gamma: 0.995
    norm_obs: true
    norm_reward: true
  null_accel_step: 0.03
  policy: MlpPolicy
  policy_kwargs:
    log_std_init: -2.3
    net_arch:
      pi:
      - 64
      - 64
      vf:
      - 64
      - 64
    ortho_init: true
  relative_baseline: rns
  relative_normalizer: 150.0
  relative_per_step: true
  relative_reward: 100.0
  residual: true
  residual_expert: rns
  residual_scale: 1.0
  target_kl: 0.02
  task: random
  use_sde: false
