# A smoke run of the whole pipeline in seconds: the shipped config's stages (cloning the optima of 16
# training tasks, one DAgger round on 2 of them with a tiny solver), 1,600 PPO env steps on 8 twin envs,
# and an evaluation in MuJoCo on 2 validation tasks at the start and at the end. It checks that the
# pipeline runs and writes a run folder; its agent is not trained.
#   python -m train --config train/configs/smoke.yml -f /tmp/smoke
SpaceManipulator-v0:
  env:
    task: random
    vec_env: twin
    n_envs: 8
    normalize: {norm_obs: true, norm_reward: false, clip_obs: 10.0}
  action:
    mode: null_speed
    drop_observations: [8, 9, 10, 12, 13, 26, 28, 29, 30]
    task_features: true
  reward: {relative: 10.0}
  clone:
    dataset: train/data/optimal_profiles
    tasks: 16
    validation_dataset: train/data/validation_profiles
    epochs: 2
    batch: 256
  dagger:
    rounds: 1
    tasks: 2
    epochs: 1
    checkpoints: [50]
    span: 5
    solver: {restarts: 2, coarse_evals: 2, keep: 1, fine_evals: 1}
  algo:
    name: ppo
    n_timesteps: 1600
    critic_warmup: 1
    policy: MlpPolicy
    policy_kwargs: {net_arch: {pi: [64, 64], vf: [64, 64]}, log_std_init: -4.6}
    n_steps: 100
    batch_size: 400
    n_epochs: 1
    learning_rate: 1.0e-5
  run:
    seed: 0
    eval_seeds: 900-901
    eval_freq: 800
    save_freq: 0
