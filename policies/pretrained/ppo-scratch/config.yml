# Settings of this run (python -m train). --resume RUN continues it with them;
# --config RUN/config.yml starts a new run with them.
SpaceManipulator-v0:
  env:
    task: random
    kwargs: {}
    n_envs: 256
    vec_env: twin
    normalize:
      norm_obs: true
      norm_reward: true
      clip_obs: 10.0
      gamma: 0.99
  action:
    mode: null_accel
    residual: false
    expert: dme
    expert_kwargs: {}
    residual_scale: 0.5
    null_accel_step: 0.024433251955544775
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
    expert: solver
    mpc_iterations: 30
    mpc_coef: 8
  algo:
    name: sac
    n_timesteps: 999808
    critic_warmup: 0
    policy: MlpPolicy
    policy_kwargs:
      net_arch:
      - 128
      - 128
      log_std_init: -1.574907638098782
      use_sde: false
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
    seed: 2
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
