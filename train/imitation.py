"""Behaviour cloning of an analytic expert before PPO (``bc_warmstart`` samples).

States come from rollouts of the training env (same wrappers). At every state the label
is the agent action that makes the env apply the expert's action
(:meth:`policies.action_modes.ActionSpec.imitation_target`). The rollouts are driven by
that label plus Gaussian noise of ``bc_noise`` (DART), so the actor also sees, and learns
to recover from, states slightly off the expert's path.
"""

from __future__ import annotations

import numpy as np
import torch
from stable_baselines3 import PPO

from envs.tasks import require_not_evaluation
from policies import make_policy
from train.config import RunConfig
from train.environments import make_base_env
from train.wrappers import ActionModeWrapper


def collect_demonstrations(cfg: RunConfig, samples: int) -> tuple[np.ndarray, np.ndarray, int]:
    """(observations [samples, obs], agent-action labels [samples, agent_dim], episodes begun).

    Tasks: ``cfg.bc_seeds`` when given (cycled; e.g. tasks an ``optimal`` expert has in
    its cache), otherwise random draws from ``cfg.seed + 10000`` on.
    """
    require_not_evaluation(cfg.bc_seeds, "bc_seeds")
    expert = make_policy(cfg.bc_expert, **cfg.bc_expert_kwargs)
    env = ActionModeWrapper(make_base_env(cfg), cfg.action_spec())
    rng = np.random.default_rng(cfg.seed)
    seeds = cfg.bc_seeds

    def reset(episode: int) -> np.ndarray:
        seed = seeds[episode % len(seeds)] if seeds else (cfg.seed + 10_000 if episode == 0 else None)
        obs, _ = env.reset(seed=seed) if seeds or episode == 0 else env.reset()
        expert.reset(env)
        return obs

    observations, targets = [], []
    episode = 0
    obs = reset(episode)
    while len(observations) < samples:
        target = env.imitation_target(expert)
        observations.append(obs)
        targets.append(target)
        drive = np.clip(target + rng.normal(0.0, cfg.bc_noise, target.shape), -1.0, 1.0) if cfg.bc_noise else target
        obs, _, terminated, truncated, _ = env.step(drive.astype(np.float32))
        if (terminated or truncated) and len(observations) < samples:
            episode += 1
            obs = reset(episode)
    env.close()
    return np.asarray(observations, dtype=np.float32), np.asarray(targets, dtype=np.float32), episode + 1


def behaviour_cloning(model: PPO, cfg: RunConfig) -> dict[str, float]:
    """Fit the actor's mean action to ``cfg.bc_expert`` on ``cfg.bc_warmstart`` states (MSE, Adam).

    VecNormalize's observation statistics are updated with the collected states first, so
    PPO starts from the normalization the actor was fitted on. Returns metrics for
    ``metadata.json``.
    """
    raw, targets, episodes = collect_demonstrations(cfg, cfg.bc_warmstart)
    vec_normalize = model.get_vec_normalize_env()
    if vec_normalize is not None and vec_normalize.norm_obs:
        vec_normalize.obs_rms.update(raw)
        raw = vec_normalize.normalize_obs(raw)
    obs_t = torch.as_tensor(raw, device=model.device)
    target_t = torch.as_tensor(targets, device=model.device)
    optimizer = torch.optim.Adam(model.policy.parameters(), lr=cfg.bc_learning_rate)
    generator = torch.Generator().manual_seed(cfg.seed)
    losses = []
    for _ in range(cfg.bc_epochs):
        order = torch.randperm(len(obs_t), generator=generator)
        for start in range(0, len(obs_t), 256):
            idx = order[start:start + 256]
            mean = model.policy.get_distribution(obs_t[idx]).distribution.mean
            loss = torch.nn.functional.mse_loss(mean, target_t[idx])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            losses.append(loss.item())
    return {"bc_samples": float(len(obs_t)), "bc_episodes": float(episodes),
            "bc_final_loss": float(np.mean(losses[-10:])), "bc_target_mean_square": float((target_t**2).mean())}
