# Behaviour cloning of the off-line optimum (policies.optimal) on 40 training tasks, seeds 100-139,
# whose solutions are cached in policies/pretrained/optimal_cache_train.json (solved by
#   python -m policies.solve_optimal --seeds 100-139 --no-reference --n-coef 8 --budget 45 \
#       --cache policies/pretrained/optimal_cache_train.json
# ). Imitation only (n_timesteps 0): the study of README "Training", which asks whether a
# policy of the state that reproduces the optimum on its training tasks generalizes to new ones.
# Run from the repository root (the cache path is relative to it):
#   python -m train --config train/configs/bc_optimal.yml -f runs --name bc_optimal
SpaceManipulator-v0:
  n_timesteps: 0
  n_envs: 1
  task: random
  residual: false
  action_mode: null_accel
  null_accel_step: 0.05
  bc_warmstart: 12000          # 3 passes over the 40 tasks, driven with DART noise of bc_noise
  bc_expert: optimal
  bc_expert_kwargs: {cache_path: policies/pretrained/optimal_cache_train.json, solve_missing: false}
  bc_seeds: 100-139
  bc_noise: 0.3
  bc_epochs: 60
  normalize: {norm_obs: true, norm_reward: true, gamma: 0.995, clip_obs: 10.0}
  policy: MlpPolicy
  n_steps: 1000
  batch_size: 200
  learning_rate: 1.0e-4
  policy_kwargs: {log_std_init: -2.3, net_arch: {pi: [128, 128], vf: [64, 64]}}
  relative_reward: 100.0
