"""Behaviour cloning: the one fit of an actor's mean to labels (:func:`fit_actor`), and the cloning of an
analytic expert before the algorithm (``expert.samples``).

States come from rollouts of the training env (same wrappers). At every state the label
is the agent action that makes the env apply the expert's action
(:meth:`policies.action_modes.ActionSpec.imitation_target`). The rollouts are driven by
that label plus Gaussian noise of ``expert.noise`` (DART), so the actor also sees, and learns
to recover from, states slightly off the expert's path. The stages' cloning of solved tasks
(``train.stages``) fits with the same :func:`fit_actor`.
"""

from __future__ import annotations

import numpy as np
import torch
from stable_baselines3.common.base_class import BaseAlgorithm

from envs.seeds import require_not_evaluation
from policies import make_policy
from policies.twin_rollout import ObservationNormalizer, actor_mean, actor_parameters
from train.config import RunConfig
from train.environments import make_base_env
from train.wrappers import ActionModeWrapper


def collect_demonstrations(cfg: RunConfig, samples: int) -> tuple[np.ndarray, np.ndarray, int]:
    """(observations [samples, obs], agent-action labels [samples, agent_dim], episodes begun).

    Tasks: ``expert.seeds`` when given (cycled; e.g. tasks an ``optimal`` expert has in
    its cache), otherwise random draws from ``cfg.training_seed_start`` (training seeds) on.
    """
    require_not_evaluation(cfg.expert.seeds, "expert.seeds")
    expert = make_policy(cfg.expert.policy, **cfg.expert.policy_kwargs)
    env = ActionModeWrapper(make_base_env(cfg), cfg.action_spec())
    rng = np.random.default_rng(cfg.run.seed)
    seeds = cfg.expert.seeds
    noise = cfg.expert.noise

    def reset(episode: int) -> np.ndarray:
        seed = seeds[episode % len(seeds)] if seeds else (cfg.training_seed_start if episode == 0 else None)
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
        drive = np.clip(target + rng.normal(0.0, noise, target.shape), -1.0, 1.0) if noise else target
        obs, _, terminated, truncated, _ = env.step(drive.astype(np.float32))
        if (terminated or truncated) and len(observations) < samples:
            episode += 1
            obs = reset(episode)
    env.close()
    return np.asarray(observations, dtype=np.float32), np.asarray(targets, dtype=np.float32), episode + 1


def normalizer_of(model: BaseAlgorithm) -> ObservationNormalizer:
    """The model's VecNormalize observation statistics as a transform (identity without normalization)."""
    return ObservationNormalizer.from_vec_normalize(model.get_vec_normalize_env(), model.observation_space.shape[0])


def fit_actor(model: BaseAlgorithm, observations: np.ndarray, targets: np.ndarray, epochs: int, learning_rate: float,
              batch: int, seed: int) -> float:
    """The one behaviour-cloning loop: MSE of the actor's deterministic action (``actor_mean``) on
    ``observations`` [M×obs] (agent view, unnormalized; normalized here with the model's VecNormalize
    statistics) against ``targets`` [M×action_dim], by Adam on the actor's parameters (``actor_parameters``)
    with a cosine schedule down to a twentieth of ``learning_rate``; returns the last epoch's mean loss."""
    obs = torch.as_tensor(normalizer_of(model)(observations))
    target = torch.as_tensor(np.asarray(targets, dtype=np.float32).reshape(len(obs), -1))
    optimizer = torch.optim.Adam(actor_parameters(model.policy), lr=learning_rate)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, max(epochs, 1), eta_min=learning_rate / 20)
    generator = torch.Generator().manual_seed(seed)
    loss_sum = float("nan")
    for _ in range(epochs):
        order = torch.randperm(len(obs), generator=generator)
        loss_sum = 0.0
        for start in range(0, len(obs), batch):
            idx = order[start:start + batch]
            loss = torch.nn.functional.mse_loss(actor_mean(model.policy, obs[idx]), target[idx])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            loss_sum += loss.item() * len(idx)
        schedule.step()
        loss_sum /= len(obs)
    return loss_sum


def behaviour_cloning(model: BaseAlgorithm, cfg: RunConfig) -> dict[str, float]:
    """Fit the actor's mean action to ``expert.policy`` on ``expert.samples`` states (:func:`fit_actor`).

    VecNormalize's observation statistics are updated with the collected states first, so
    the algorithm starts from the normalization the actor was fitted on. Returns metrics for
    ``metadata.json``.
    """
    raw, targets, episodes = collect_demonstrations(cfg, cfg.expert.samples)
    vec_normalize = model.get_vec_normalize_env()
    if vec_normalize is not None and vec_normalize.norm_obs:
        vec_normalize.obs_rms.update(raw)
    loss = fit_actor(model, raw, targets, cfg.expert.epochs, cfg.expert.learning_rate, 256, cfg.run.seed)
    return {"bc_samples": float(len(raw)), "bc_episodes": float(episodes), "bc_final_loss": loss,
            "bc_target_mean_square": float((np.asarray(targets) ** 2).mean())}
