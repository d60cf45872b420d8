# Exploratory PPO config (README "Training", what else was tried).
# Residual on rns, null-acceleration action (step 0.03), σ = 0.3, torque reward per step against a
# shadow rns episode (relative_per_step), on a constant 150 N·m·s scale. Stopped at 40k steps.
# python -m train --config train/configs/experiments/rate_residual_counterfactual.yml --seed 1 -f runs --name rate_residual_counterfactual --eval-freq 10000 --save-freq 0
SpaceManipulator-v0:
  action_mode: null_accel
  batch_size: 200
  bc_warmstart: 0
  clip_range: 0.2
  ent_coef: 0.0
  env_kwargs: {}
  gae_lambda: 0.95
  gamma: 0.995
  learning_rate: 0.0003
  n_envs: 2
  n_epochs: 10
  n_steps: 1000
  n_timesteps: 80000
  normalize:
    clip_obs: 10.0
    gamma: 0.995
    norm_obs: true
    norm_reward: true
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
  relative_reward: 100.0
  residual: true
  residual_expert: rns
  residual_scale: 1.0
  target_kl: 0.02
  task: random
  use_sde: false
