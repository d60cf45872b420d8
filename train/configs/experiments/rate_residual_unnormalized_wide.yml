# Exploratory PPO config (README "Training", what else was tried).
# Residual on rns, null acceleration, σ = 0.3, per-step rns baseline on a constant scale, with no
# reward normalization and no advantage normalization: a test of whether the normalizations
# turn noise-level advantages into full-size policy steps. 100k steps, 1 env.
# python -m train --config train/configs/experiments/rate_residual_unnormalized_wide.yml --seed 1 -f runs --name rate_residual_unnormalized_wide --eval-freq 10000 --save-freq 0
SpaceManipulator-v0:
  action_mode: null_accel
  batch_size: 250
  bc_warmstart: 0
  clip_range: 0.2
  ent_coef: 0.0
  env_kwargs: {}
  gae_lambda: 0.95
  gamma: 0.995
  learning_rate: 0.0001
  max_grad_norm: 10.0
  n_envs: 1
  n_epochs: 5
  n_steps: 2000
  n_timesteps: 100000
  normalize:
    clip_obs: 10.0
    gamma: 0.995
    norm_obs: true
    norm_reward: false
  normalize_advantage: false
  null_accel_step: 0.03
  policy: MlpPolicy
  policy_kwargs:
    log_std_init: -1.2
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
  relative_reward: 10.0
  residual: true
  residual_expert: rns
  residual_scale: 1.0
  target_kl: null
  task: random
  use_sde: false
