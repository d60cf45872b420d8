# SAC from scratch in the env's "path" action mode (envs.kernel.path), on the twin vector env, evaluated in
# MuJoCo (EvalCallback on validation seeds 900–949, best/ the lowest median torque ratio to pinv). The algorithm's
# settings are the card mode's tuned ones (train/configs/sac_scratch.yml), its target entropy −1 per action
# dimension (the path action has three); the path mode has no study of its own yet.
#   python -m train --config train/configs/sac_path_scratch.yml --seed 0
SpaceManipulator-v0:
  env:
    task: random
    vec_env: twin
    n_envs: 256
    kwargs: {action_mode: path}
    normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0, gamma: 0.99}
  action:
    mode: path
    drop_observations: [8, 9, 10, 12, 13, 26]
    task_features: true
  reward: {relative: 0.0}
  algo:
    name: sac
    n_timesteps: 2000000
    policy: MlpPolicy
    policy_kwargs: {net_arch: [128, 128], log_std_init: -1.574907638098782}
    learning_rate: 0.00014214864327756854
    buffer_size: 1000000
    learning_starts: 25600
    batch_size: 1024
    train_freq: 1
    gradient_steps: 1
    gamma: 0.99
    tau: 0.005
    ent_coef: auto
    target_entropy: -3.0
    use_sde: false
  run:
    seed: 0
    eval_seeds: 900-949
    eval_freq: 250000
    save_freq: 0
    best_metric: median_ratio
