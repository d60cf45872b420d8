# PPO from scratch in the env's "path" action mode (envs.kernel.path: the null speed and the rate of the hand
# reference's bounded correction along and across the line), on the twin vector env, evaluated in MuJoCo
# (EvalCallback on validation seeds 900–949, best/ the lowest median torque ratio to pinv). The algorithm's
# settings are the card mode's tuned ones (train/configs/ppo_scratch.yml: Optuna's best trial there); the path
# mode has no study of its own yet.
#   python -m train --config train/configs/ppo_path_scratch.yml --seed 0
SpaceManipulator-v0:
  env:
    task: random
    vec_env: twin
    n_envs: 256
    kwargs: {action_mode: path}
    normalize: {norm_obs: true, norm_reward: false, clip_obs: 10.0}
  action:
    mode: path
    drop_observations: [8, 9, 10, 12, 13, 26, 28, 29, 30]
    task_features: true
  reward: {relative: 10.0}
  algo:
    name: ppo
    n_timesteps: 10000000
    policy: MlpPolicy
    policy_kwargs: {net_arch: {pi: [128, 128], vf: [128, 128]}, log_std_init: -4.630902543324002}
    n_steps: 100
    batch_size: 6400
    n_epochs: 3
    gamma: 0.98
    gae_lambda: 1.0
    learning_rate: 2.4809706514575186e-05
    clip_range: 0.1
    target_kl: 0.01
    ent_coef: 0.0
    use_sde: false
  run:
    seed: 0
    eval_seeds: 900-949
    eval_freq: 250000
    save_freq: 0
    best_metric: median_ratio
