"""The training and evaluation envs of a run: gym.make, the reward and action wrappers, VecEnv.

Wrapper order, innermost first: :class:`~train.wrappers.RelativeTorqueReward` (when
``relative_reward`` > 0), SB3's ``Monitor`` (so logged episode returns are the rewards the
agent learns from), then :class:`~train.wrappers.ActionModeWrapper`. With ``vec_env: twin``
the training envs are one :class:`~train.twin_vec_env.TwinVecEnv`, which applies the action
mode and records episodes as ``Monitor`` itself; evaluation always runs the MuJoCo env.
"""

from __future__ import annotations

import functools
import multiprocessing
import signal
from typing import Any

import gymnasium as gym
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv

import envs  # noqa: F401  (registers the env in this and in worker processes)
from envs.settings import EnvSettings
from train.config import RunConfig
from train.wrappers import ActionModeWrapper, RelativeTorqueReward

MONITOR_KWARGS = {"info_keywords": ("episode_torque", "success")}


class FixedSeedCycle(gym.Wrapper):
    """Reset through a fixed list of seeds, so every evaluation sees the same tasks; every step's info
    says which (``info["task_seed"]``)."""

    def __init__(self, env: gym.Env, seeds: list[int]) -> None:
        super().__init__(env)
        self.seeds = list(seeds)
        self._next = 0
        self.task_seed = self.seeds[0]

    def reset(self, **kwargs: Any):
        kwargs["seed"] = self.task_seed = self.seeds[self._next % len(self.seeds)]
        self._next += 1
        return self.env.reset(**kwargs)

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, {**info, "task_seed": self.task_seed}


def make_base_env(cfg: RunConfig, task: str | None = None) -> gym.Env:
    """gym.make with the run's env kwargs, plus the relative-torque reward when configured.

    In a SubprocVecEnv worker it also ignores SIGINT: Ctrl-C reaches the whole process
    group, and the main process stops the workers itself after saving the run.
    """
    if multiprocessing.parent_process() is not None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    env = gym.make(cfg.env.id, task=task or cfg.env.task, **cfg.env.kwargs)
    if cfg.reward.relative:
        reward = cfg.reward
        env = RelativeTorqueReward(env, scale=reward.relative, baseline=reward.baseline, per_step=reward.per_step,
                                   normalizer=reward.normalizer)
    return env


def wrap_action(env: gym.Env, cfg: RunConfig) -> gym.Env:
    """The agent's action mode on top of ``env`` (nothing to add for a plain joint action)."""
    spec = cfg.action_spec()
    plain = not (spec.residual or spec.action_mode != "joint" or spec.drop_observations or spec.task_features)
    return env if plain else ActionModeWrapper(env, spec)


def check_env(cfg: RunConfig) -> None:
    """Build and reset one training env here, so bad env settings fail before anything is written.

    Raises:
        ValueError: naming the env kwargs, for any error the env or a wrapper raises.
    """
    try:
        gym.spec(cfg.env.id)
    except gym.error.Error as err:
        raise ValueError(f"unknown env {cfg.env.id!r}: {err}") from None
    try:
        EnvSettings.from_kwargs(cfg.env.kwargs)
    except ValueError as err:
        raise ValueError(f"env.kwargs: {err}") from None
    try:
        env = wrap_action(make_base_env(cfg), cfg)
        env.reset(seed=cfg.run.seed)
        env.close()
        if cfg.env.vec_env == "twin":
            twin = make_twin_env(cfg, num_envs=1)
            twin.reset()
            twin.close()
    except Exception as err:  # the env validates its kwargs; wrappers their experts and baselines
        raise ValueError(f"could not build the training env {cfg.env.id} (task {cfg.env.task!r}, env.kwargs "
                         f"{cfg.env.kwargs}): {type(err).__name__}: {err}") from None


def make_twin_env(cfg: RunConfig, num_envs: int | None = None) -> VecEnv:
    """The run's training envs on the twin: ``num_envs`` (default ``n_envs``) rows.

    It records episodes as ``Monitor`` does (a ``VecMonitor`` on top would break ``EvalCallback``'s
    normalization sync, whose MuJoCo eval env has one VecEnv layer fewer).
    """
    from train.twin_vec_env import TwinVecEnv

    return TwinVecEnv(num_envs or cfg.env.n_envs, cfg.action_spec(), task=cfg.env.task, **MONITOR_KWARGS,
                      relative_reward=cfg.reward.relative, **cfg.env.kwargs)


def make_train_env(cfg: RunConfig) -> VecEnv:
    """``n_envs`` training envs (MuJoCo: SubprocVecEnv when > 1; or the twin), env i seeded with
    ``TRAINING_SEED_START + run.seed + i``: a seed is a task, so training tasks come from the training range
    (≥ 10000), never from the validation or evaluation seeds."""
    if cfg.env.vec_env == "twin":
        venv = make_twin_env(cfg)
        venv.seed(cfg.training_seed_start)
        return venv
    return make_vec_env(functools.partial(make_base_env, cfg), n_envs=cfg.env.n_envs, seed=cfg.training_seed_start,
                        vec_env_cls=SubprocVecEnv if cfg.env.n_envs > 1 else DummyVecEnv,
                        wrapper_class=functools.partial(wrap_action, cfg=cfg), monitor_kwargs=MONITOR_KWARGS)


def make_eval_env(cfg: RunConfig) -> VecEnv:
    """One env cycling through the random tasks ``run.eval_seeds`` (EvalCallback's)."""

    def factory() -> gym.Env:
        return FixedSeedCycle(wrap_action(make_base_env(cfg, task="random"), cfg), cfg.run.eval_seeds)

    return make_vec_env(factory, n_envs=1, monitor_kwargs=MONITOR_KWARGS)


def make_plain_env(cfg: RunConfig) -> gym.Env:
    """The run's MuJoCo env on random tasks with its env kwargs, no wrappers (what pinv is measured on)."""
    return gym.make(cfg.env.id, task="random", **cfg.env.kwargs)
