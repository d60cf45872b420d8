# SAC from scratch: no stages before it, trained on the twin vector env and evaluated in MuJoCo
# (EvalCallback on validation seeds 900–949, best/ the lowest median torque ratio to pinv). The sampled
# settings are those of the best trial (7) of the Optuna study
#   python -m train --optimize --config train/configs/sac_scratch.yml --study-name sac_scratch -n 500000 --n-trials 8 --n-evaluations 2
# (results/optuna/sac_scratch/: study.db, best.yml, trials.csv): median ratio 0.9995 on the tuning
# seeds 0–99 after 500k env steps. Its action is the rate of the null speed ("null_accel"), its reward the
# env's own torque term, normalized by VecNormalize. See README "Reinforcement learning alone".
#   python -m train --config train/configs/sac_scratch.yml --seed 0
SpaceManipulator-v0:
  env:
    task: random
    vec_env: twin
    n_envs: 256
    normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0, gamma: 0.99}
  action:
    mode: null_accel
    null_accel_step: 0.024433251955544775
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
    target_entropy: -6.0
    use_sde: false
  run:
    seed: 0
    eval_seeds: 900-949
    eval_freq: 250000
    save_freq: 0
    best_metric: median_ratio
