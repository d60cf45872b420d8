# SAC from scratch (no stages before it) on the twin vector env, evaluated in MuJoCo: the base of the
# Optuna study (python -m train --optimize --algo sac; the sampled settings are train/optimize.py SEARCH_SPACES).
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
    name: sac
    n_timesteps: 2000000
    policy: MlpPolicy
    policy_kwargs: {net_arch: [256, 256], log_std_init: -3.0}
    learning_rate: 3.0e-4
    buffer_size: 1000000
    learning_starts: 25600
    batch_size: 1024
    train_freq: 1
    gradient_steps: 4
    gamma: 0.99
    tau: 0.005
    ent_coef: auto
    target_entropy: -3.0
  run:
    seed: 0
    eval_seeds: 900-949
    eval_freq: 250000
    save_freq: 0
    best_metric: median_ratio
