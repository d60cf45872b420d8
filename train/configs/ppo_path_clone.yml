# The path-mode network: cloned from the path-mode optima of the training set, then DAgger on the path-mode
# solver's re-plans (train/stages.py), in the env's "path" action mode (envs.kernel.path: the null speed and the
# rate of the hand reference's bounded correction along and across the line). The sets are solved by
#   python -m policies.solve_optimal --dataset train/data/path_profiles --seeds 10000-12047 \
#       --env-kwargs action_mode:path --restarts 4 --coarse-evals 400 --fine-evals 20 --workers 2
#   python -m policies.solve_optimal --dataset train/data/path_validation_profiles --seeds 0-127 \
#       --env-kwargs action_mode:path --restarts 4 --coarse-evals 400 --fine-evals 20 --workers 2
# and the agent is trained by
#   python -m train --config train/configs/ppo_path_clone.yml --seed 0
SpaceManipulator-v0:
  env:
    task: random
    vec_env: twin
    n_envs: 256
    kwargs: {action_mode: path}
    normalize: {norm_obs: true, norm_reward: false, clip_obs: 10.0}
  # what the agent sees: the card agent's view (no hand error, joint rates, null speed or previous action),
  # the correction's state δ/R, and not the previous path action (33, 34), which a clone would copy
  action:
    mode: path
    drop_observations: [8, 9, 10, 12, 13, 26, 28, 29, 30, 33, 34]
    task_features: true
  reward: {relative: 10.0}
  clone:
    dataset: train/data/path_profiles
    tasks: 0  # the whole set (seeds 10000-12047)
    validation_dataset: train/data/path_validation_profiles
    epochs: 40
    batch: 1024
    learning_rate: 1.0e-3
  # the re-planning solver, warm-started from the task's optimum (its third start): the path triples the
  # coefficients, so more evaluations than the card mode's 30
  dagger:
    rounds: 2
    tasks: 256
    epochs: 10
    solver: {restarts: 3, coarse_evals: 60, fine_evals: 6, keep: 1}
  algo:
    name: ppo
    n_timesteps: 0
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
