# The best trial of Optuna study 'ppo_path_scratch' (sqlite:///results/optuna/ppo_path_scratch/study.db): trial 9, median
# torque ratio to pinv 1.0127 on its tuning seeds after 1000000 env steps.
# python -m train --config results/optuna/ppo_path_scratch/best.yml
SpaceManipulator-v0:
  env:
    task: random
    kwargs:
      action_mode: path
    n_envs: 1024
    vec_env: twin
    normalize:
      norm_obs: true
      norm_reward: false
      clip_obs: 10.0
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
    task_features: true
    spline_coef: 12
    spline_steps: 100
  reward:
    relative: 10.0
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
    name: ppo
    n_timesteps: 1000000
    critic_warmup: 0
    policy: MlpPolicy
    policy_kwargs:
      net_arch:
        pi:
        - 64
        - 64
        vf:
        - 64
        - 64
      log_std_init: -4.236302958041521
    n_steps: 100
    batch_size: 25600
    n_epochs: 10
    gamma: 0.995
    gae_lambda: 0.95
    learning_rate: 0.0001862259618685198
    clip_range: 0.1
    target_kl: 0.01
    ent_coef: 0.0
    use_sde: false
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
