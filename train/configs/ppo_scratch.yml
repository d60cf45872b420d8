# PPO from scratch (no stages before it) on the twin vector env, evaluated in MuJoCo: the base of the
# Optuna study (python -m train --optimize; the sampled settings are train/optimize.py SEARCH_SPACES).
SpaceManipulator-v0:
  env:
    task: random
    vec_env: twin
    n_envs: 256
    normalize: {norm_obs: true, norm_reward: false, clip_obs: 10.0}
  action:
    mode: null_speed
    drop_observations: [8, 9, 10, 12, 13, 26, 28, 29, 30]
    task_features: true
  reward: {relative: 10.0}
  algo:
    name: ppo
    n_timesteps: 10000000
    policy: MlpPolicy
    policy_kwargs: {net_arch: {pi: [64, 64], vf: [64, 64]}, log_std_init: -2.3}
    n_steps: 100
    batch_size: 6400
    n_epochs: 5
    gamma: 0.99
    gae_lambda: 0.95
    learning_rate: 3.0e-4
    clip_range: 0.2
    ent_coef: 0.0
  run:
    seed: 0
    eval_seeds: 900-949
    eval_freq: 500000
    save_freq: 0
    best_metric: median_ratio
