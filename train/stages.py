"""The stages before PPO that learn from solved tasks: cloning and DAgger.

Read top to bottom, as :func:`pretrain` runs them (each is skipped when its setting is 0):

1. **Clone** the optimal profiles of the training set (``clone.dataset``), replayed in
   the exact twin as (observation, action) pairs (``train.dataset``), by MSE on the actor's
   mean. A set solved in a ``path`` mode teaches the agent's ``path`` mode of the same name.
   VecNormalize's observation statistics are fitted on those observations first and stay
   frozen afterwards, so every later stage (and the loader) sees the same inputs.
2. **DAgger** (``train.dagger``): the clone drives the twin, the solver re-plans from the
   states it reaches, and the actor is refitted on all labels so far.

After each stage the actor is scored on validation tasks (``clone.validation_dataset``,
seeds 0–999 solved like the training set): the median over tasks of the actor's exact-twin
torque over the optimum's. With ``clone.snapshots`` each stage's agent is saved under
``RUN/stages/NAME/`` (loadable with ``make_policy("ppo:RUN/stages/NAME")``), so that the
stage table is measured in MuJoCo.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch
from stable_baselines3 import PPO

from envs.settings import PATH_AXES, EnvSettings
from envs.seeds import TRAINING_SEED_START, VALIDATION_SEEDS
from envs.twin import Twin
from policies import profile_set
from policies.action_modes import task_features
from policies.twin_rollout import policy_rollout
from train.config import RunConfig
from train.dagger import dagger_labels
from train.dataset import replay
from train.imitation import fit_actor, normalizer_of

Log = Callable[[str], None]


@dataclass
class Demonstrations:
    """Agent-view observations [M×obs] (float32, unnormalized) and action labels [M×action_dim]."""

    observations: np.ndarray
    actions: np.ndarray

    def __add__(self, other: "Demonstrations") -> "Demonstrations":
        return Demonstrations(np.concatenate([self.observations, other.observations]),
                              np.concatenate([self.actions, other.actions]))


def agent_view(cfg: RunConfig, observations: np.ndarray, seeds: np.ndarray, twin: Twin) -> np.ndarray:
    """The agent's observations [N×T×obs] of env observations [N×T×31] on tasks ``seeds``."""
    spec = cfg.action_spec()
    task = None
    if spec.task_features:
        tasks = twin.tasks_from_seeds([int(s) for s in seeds])
        task = np.repeat(task_features(tasks["q_start"], tasks["delta"])[:, None], observations.shape[1], 1)
    return spec.observe(observations, None, task)


def check_seed_range(path: str, seeds: np.ndarray, training: bool) -> None:
    """Refuse a training set with seeds below the training range, or a validation set outside 0–999."""
    if training and any(int(s) < TRAINING_SEED_START for s in seeds):
        raise ValueError(f"{path} must hold training seeds (≥ {TRAINING_SEED_START}) only")
    if not training and any(int(s) not in VALIDATION_SEEDS for s in seeds):
        raise ValueError(f"{path} must hold validation seeds ({VALIDATION_SEEDS.start}–{VALIDATION_SEEDS.stop - 1}) only")


def check_action_mode(cfg: RunConfig, folder: str) -> None:
    """Refuse a set solved in another env action mode than the run's (``meta.json``'s ``env_kwargs``), or one whose
    mode is not the agent's (a ``null_speed`` agent learns a card-mode set, a ``path`` agent a ``path`` set)."""
    def path_mode(mode: str) -> str | None:  # the path mode a set or an agent is in (None: a null-space one)
        return mode if mode in PATH_AXES else None

    meta = profile_set.read_meta(folder) or {}
    solved = meta.get("env_kwargs", {}).get("action_mode", "null_speed")
    env_mode = cfg.env.kwargs.get("action_mode", "null_speed")
    agent_mode = cfg.action.mode
    if solved != env_mode or path_mode(agent_mode) != path_mode(solved):
        raise ValueError(f"{folder} was solved in the env's {solved!r} action mode; this run's env is in {env_mode!r} "
                         f"and its agent in {agent_mode!r}")


def check_datasets(cfg: RunConfig) -> None:
    """The stage sets' seed ranges and action modes, checked before an env or a model is built (raises ValueError)."""
    if cfg.clone.dataset:
        check_seed_range(cfg.clone.dataset, profile_set.load(cfg.clone.dataset).seed, training=True)
        check_action_mode(cfg, cfg.clone.dataset)
    if cfg.clone.validation_dataset:
        check_seed_range(cfg.clone.validation_dataset, profile_set.load(cfg.clone.validation_dataset).seed,
                         training=False)
        check_action_mode(cfg, cfg.clone.validation_dataset)


class Validation:
    """The median over validation tasks of the actor's exact-twin torque / the optimum's (lower is better)."""

    def __init__(self, cfg: RunConfig, twin: Twin) -> None:
        data = profile_set.load(cfg.clone.validation_dataset)
        check_seed_range(cfg.clone.validation_dataset, data.seed, training=False)
        self.twin, self.spec = twin, cfg.action_spec()
        self.tasks = twin.tasks_from_seeds([int(s) for s in data.seed])
        self.optimum = data.twin_torque
        self.pinv = data.pinv_torque

    def scores(self, model: PPO) -> dict[str, float]:
        out = policy_rollout(model.policy, self.spec, normalizer_of(model), self.twin, self.tasks)
        return {"to_optimum": float(np.median(out.torque / self.optimum)),
                "to_pinv": float(np.median(out.torque / self.pinv)), "success": float(out.success.mean())}

    def __call__(self, model: PPO) -> float:
        return self.scores(model)["to_optimum"]


def pretrain(model: PPO, cfg: RunConfig, folder: str | None, save: Callable[[PPO, str], None],
             log: Log = print) -> dict[str, float]:
    """Run the configured stages on ``model``; returns metrics for ``metadata.json``."""
    clone, dagger, seed = cfg.clone, cfg.dagger, cfg.run.seed
    torch.manual_seed(seed)
    twin = Twin(EnvSettings.from_kwargs({**cfg.env.kwargs, "task": "random"}))
    data = profile_set.load(clone.dataset)
    check_seed_range(clone.dataset, data.seed, training=True)
    if clone.tasks:
        data = data.select(slice(0, clone.tasks))
    validation = Validation(cfg, twin)
    metrics: dict[str, float] = {"dataset_tasks": float(len(data))}

    def checkpoint(name: str) -> None:
        scores = validation.scores(model)
        metrics.update({f"{name}_validation_{k}": v for k, v in scores.items()})
        log(f"stage {name}: validation median torque / optimum {scores['to_optimum']:.4f}, / pinv "
            f"{scores['to_pinv']:.4f}, success {scores['success']:.3f}")
        if clone.snapshots and folder is not None:
            save(model, os.path.join(folder, "stages", name))

    # 1. clone the optima
    started = time.perf_counter()
    traj = replay(data, twin)
    view = agent_view(cfg, traj.observations, data.seed, twin).reshape(-1, cfg.action_spec().observation_size)
    demos = Demonstrations(view, traj.actions.reshape(len(view), -1))
    vec_normalize = model.get_vec_normalize_env()
    if vec_normalize is not None and vec_normalize.norm_obs:
        vec_normalize.obs_rms.update(demos.observations)
        vec_normalize.training = False  # frozen from here on: the actor is fitted to these statistics
    metrics["clone_loss"] = fit_actor(model, demos.observations, demos.actions, clone.epochs, clone.learning_rate,
                                      clone.batch, seed)
    metrics["clone_seconds"] = time.perf_counter() - started
    checkpoint("clone")

    # 2. DAgger
    rng = np.random.default_rng(seed)
    for round_ in range(1, dagger.rounds + 1):
        started = time.perf_counter()
        idx = rng.choice(len(data), size=min(dagger.tasks, len(data)), replace=False)
        obs, labels = dagger_labels(model, cfg.action_spec(), data.seed[idx], data.coefficients[idx], dagger, twin,
                                    log=log)
        task_seeds = np.tile(data.seed[idx], len(obs) // len(idx))
        view = agent_view(cfg, obs[:, None], task_seeds, twin)[:, 0]
        demos = demos + Demonstrations(view, labels.reshape(len(view), -1))
        metrics[f"dagger{round_}_loss"] = fit_actor(model, demos.observations, demos.actions, dagger.epochs,
                                                    dagger.learning_rate, clone.batch, seed + round_)
        metrics[f"dagger{round_}_seconds"] = time.perf_counter() - started
    if dagger.rounds:
        checkpoint("dagger")

    return metrics
