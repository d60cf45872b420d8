# Exploratory PPO config (README "Training", what else was tried).
# Residual on rns, a knot every 1 s, gSDE resampled once per episode (10 decisions), log_std_init −2.
# Stopped at 4k decisions (40k env steps).
# python -m train --config train/configs/experiments/knots_residual_gsde.yml --seed 1 -f runs --name knots_residual_gsde --eval-freq 1000 --save-freq 0
SpaceManipulator-v0:
  action_mode: null_knots
  batch_size: 50
  bc_warmstart: 0
  clip_range: 0.2
  ent_coef: 0.0
  env_kwargs: {}
  gae_lambda: 0.95
  gamma: 0.99
  knot_hold: 10
  learning_rate: 0.0003
  n_envs: 1
  n_epochs: 10
  n_steps: 200
  n_timesteps: 10000
  normalize:
    clip_obs: 10.0
    gamma: 0.995
    norm_obs: true
    norm_reward: true
  null_accel_step: 0.03
  policy: MlpPolicy
  policy_kwargs:
    log_std_init: -2.0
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
  sde_sample_freq: 10
  target_kl: 0.03
  task: random
  use_sde: true
