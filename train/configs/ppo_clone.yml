# PPO started from the clone: the shipped config's first stage (cloning the optima of the training set)
# and its PPO settings, without DAgger, for the learning curves (python -m evaluate.learning_curves).
#   python -m train --config train/configs/ppo_clone.yml --seed 0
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
  clone:
    dataset: train/data/optimal_profiles
    tasks: 5120
    validation_dataset: train/data/validation_profiles
    epochs: 40
    batch: 1024
    learning_rate: 1.0e-3
  dagger: {rounds: 0}
  algo:
    name: ppo
    n_timesteps: 5000000
    critic_warmup: 4
    policy: MlpPolicy
    policy_kwargs: {net_arch: {pi: [256, 256], vf: [256, 256]}, log_std_init: -4.6}
    n_steps: 100
    batch_size: 2560
    n_epochs: 5
    gamma: 0.99
    gae_lambda: 0.95
    learning_rate: 1.0e-5
    clip_range: 0.1
    target_kl: 0.01
    ent_coef: 0.0
  run:
    seed: 0
    eval_seeds: 900-949
    eval_freq: 250000
    save_freq: 0
    best_metric: median_ratio
