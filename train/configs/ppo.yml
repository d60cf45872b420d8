# PPO hyperparameters for SpaceManipulator-v0 (rl-zoo3 style: one block per env id).
# Keys other than the "env/run" ones go to stable_baselines3.PPO.
SpaceManipulator-v0:
  n_timesteps: 300000
  n_envs: 2
  task: random
  residual: false
  residual_expert: pinv
  residual_scale: 0.5
  bc_warmstart: 0
  normalize: {norm_obs: true, norm_reward: true, gamma: 0.995, clip_obs: 10.0}
  env_kwargs: {}
  policy: MlpPolicy
  n_steps: 1000
  batch_size: 200
  n_epochs: 10
  gamma: 0.995
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  clip_range: 0.2
  ent_coef: 0.0
  use_sde: true
  sde_sample_freq: -1
  policy_kwargs: {log_std_init: -3.0, net_arch: {pi: [64, 64], vf: [64, 64]}, ortho_init: true}
  action_mode: null_accel
  null_accel_step: 0.03
  relative_reward: 100.0
