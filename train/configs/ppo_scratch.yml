# PPO from scratch: no stages before it (no cloning, no DAgger), trained on the twin vector env and
# evaluated in MuJoCo (EvalCallback on validation seeds 900–949, best/ the lowest median torque ratio to
# pinv). The sampled settings are those of the best trial (13) of the Optuna study
#   python -m train --optimize --config train/configs/ppo_scratch.yml --study-name ppo_scratch -n 2000000 --n-trials 40
# (stopped after 16 trials; results/optuna/ppo_scratch/: study.db, best.yml, trials.csv): median ratio
# 1.0021 on the tuning seeds 0–99 after 2M env steps. See README "Reinforcement learning alone".
#   python -m train --config train/configs/ppo_scratch.yml --seed 0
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
