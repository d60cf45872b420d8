# PPO on the MuJoCo env alone, with no stages: the residual on the reaction-null-space expert,
# 1-D null-acceleration action, torque reward relative to pinv (the agent shipped before the
# training set existed; see README "Training"). The tests' tiny runs start from this file.
#   python -m train --config train/configs/ppo_mujoco.yml
SpaceManipulator-v0:
  env:
    task: random
    n_envs: 2
    normalize: {norm_obs: true, norm_reward: true, gamma: 0.995, clip_obs: 10.0}
  action: {mode: null_accel, null_accel_step: 0.03, residual: true, expert: rns, residual_scale: 1.0}
  reward: {relative: 100.0}
  algo:
    name: ppo
    n_timesteps: 150000
    policy: MlpPolicy
    n_steps: 1000
    batch_size: 200
    n_epochs: 5
    gamma: 0.995
    gae_lambda: 0.95
    learning_rate: 1.0e-4
    target_kl: 0.02
    clip_range: 0.2
    ent_coef: 0.0
    policy_kwargs: {log_std_init: -2.3, net_arch: {pi: [64, 64], vf: [64, 64]}, ortho_init: true}
