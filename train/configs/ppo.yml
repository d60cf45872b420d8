# Settings of the shipped agent (rl-zoo3 style: one block per env id), one mapping per section of
# train/config.py RunConfig; the algo section holds the stable_baselines3.PPO arguments too. Unknown
# keys are refused.
#
# The agent learns from the training set of solved tasks (train/data/optimal_profiles, made by
# `python -m policies.solve_optimal --dataset train/data/optimal_profiles --seeds 10000-15119`),
# in stages (train/stages.py): cloning the optima, DAgger on the solver's re-plans, then PPO
# fine-tuning on the twin vector env. See README "Training".
SpaceManipulator-v0:
  env:
    task: random
    vec_env: twin
    n_envs: 256
    normalize: {norm_obs: true, norm_reward: false, clip_obs: 10.0}
  # what the agent sees and does: the null speed along n(q); the env's observations without the
  # hand error, joint rates, null speed and previous action (a field over the configuration), and
  # the task (start configuration and displacement)
  action:
    mode: null_speed
    drop_observations: [8, 9, 10, 12, 13, 26, 28, 29, 30]
    task_features: true
  # PPO on the twin: torque relative to pinv
  reward: {relative: 10.0}
  # stages before PPO
  clone:
    dataset: train/data/optimal_profiles
    tasks: 20480  # the whole training set (seeds 10000-30479)
    validation_dataset: train/data/validation_profiles
    epochs: 40
    batch: 1024
    learning_rate: 1.0e-3
  dagger: {rounds: 2, tasks: 256, epochs: 10}
  # small exploration, the critic fitted first
  algo:
    name: ppo
    n_timesteps: 204800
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
    eval_freq: 51200
    save_freq: 0
