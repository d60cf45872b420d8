# The best trial of Optuna study 'sac_path_scratch' (sqlite:///results/optuna/sac_path_scratch/study.db): trial 7, median
# torque ratio to pinv 1.3437 on its tuning seeds after 500000 env steps.
# python -m train --config results/optuna/sac_path_scratch/best.yml
SpaceManipulator-v0:
  env:
    task: random
    kwargs:
      action_mode: path
    n_envs: 256
    vec_env: twin
    normalize:
      norm_obs: true
      norm_reward: true
      clip_obs: 10.0
      gamma: 0.99
  action:
    mode: path
    residual: false
    expert: dme
    expert_kwargs: {}
    residual_scale: 0.5
    null_accel_step: 0.03
    knot_hold: 10
    drop_observations:
    - 8
    - 9
    - 10
    - 12
    - 13
    - 26
    - 28
    - 29
    - 30
    - 33
    - 34
    task_features: true
    spline_coef: 12
    spline_steps: 100
  reward:
    relative: 0.0
    baseline: pinv
    per_step: false
    normalizer: null
  expert:
    samples: 0
    policy: dme
    policy_kwargs: {}
    seeds: []
    noise: 0.0
    epochs: 30
    learning_rate: 0.001
  clone:
    dataset: null
    tasks: 0
    validation_dataset: null
    epochs: 40
    batch: 1024
    learning_rate: 0.001
    snapshots: true
  dagger:
    rounds: 0
    tasks: 256
    epochs: 10
    learning_rate: 0.0003333333333333333
    checkpoints:
    - 10
    - 30
    - 50
    - 70
    span: 20
    solver:
      n_coef: 12
      restarts: 4
      random_scales:
      - 0.15
      - 0.3
      - 0.5
      coarse_control_dt: 0.05
      coarse_evals: 30
      keep: 1
      fine_evals: 4
      error_weight: 1000.0
      memory: 8
      bound: 1.0
      seed: 0
      path_scale: 0.5
    expert: solver
    mpc_iterations: 30
    mpc_coef: 8
  algo:
    name: sac
    n_timesteps: 500000
    critic_warmup: 0
    policy: MlpPolicy
    policy_kwargs:
      net_arch:
      - 64
      - 64
      log_std_init: -1.1497425073987153
    learning_rate: 3.003826611553303e-05
    buffer_size: 1000000
    learning_starts: 25600
    batch_size: 1024
    train_freq: 1
    gradient_steps: 4
    gamma: 0.99
    tau: 0.02
    ent_coef: auto
    target_entropy: -1.0
    use_sde: true
  run:
    seed: 0
    eval_seeds:
    - 900
    - 901
    - 902
    - 903
    - 904
    - 905
    - 906
    - 907
    - 908
    - 909
    - 910
    - 911
    - 912
    - 913
    - 914
    - 915
    - 916
    - 917
    - 918
    - 919
    - 920
    - 921
    - 922
    - 923
    - 924
    - 925
    - 926
    - 927
    - 928
    - 929
    - 930
    - 931
    - 932
    - 933
    - 934
    - 935
    - 936
    - 937
    - 938
    - 939
    - 940
    - 941
    - 942
    - 943
    - 944
    - 945
    - 946
    - 947
    - 948
    - 949
    eval_freq: 250000
    save_freq: 0
    best_metric: median_ratio
    verbose: 1
