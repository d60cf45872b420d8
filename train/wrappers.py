"""Gymnasium wrappers used for training, so the same env and torque metric serve every agent."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from policies import PseudoInverse, make_policy
from policies.base import rollout
from policies.learned import append_null_speed, integrate_null_speed


class ResidualActionWrapper(gym.ActionWrapper):
    """Env action = expert action + ``scale`` · agent action, clipped to [−1, 1].

    The expert (default: the DME expert) reads the simulator state, so it is re-bound
    on every reset. The agent's action space stays ``Box(-1, 1, (3,))``; a zero agent
    action reproduces the expert exactly.

    Args:
        env: a ``SpaceManipulator-v0`` env (any wrappers).
        expert: policy spec for :func:`policies.make_policy`, e.g. ``"dme"`` or ``"pinv"``.
        scale: residual authority, in units of the env action.
        expert_kwargs: constructor arguments for the expert.
    """

    def __init__(self, env: gym.Env, expert: str = "dme", scale: float = 0.5,
                 expert_kwargs: dict[str, Any] | None = None) -> None:
        super().__init__(env)
        if not np.isfinite(scale) or scale <= 0:
            raise ValueError(f"residual scale must be positive, got {scale!r}")
        self.expert_spec = expert
        self.expert_kwargs = dict(expert_kwargs or {})
        self.expert = make_policy(expert, **self.expert_kwargs)
        self.scale = float(scale)
        self._obs: np.ndarray | None = None

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self.expert.reset(self.env)
        self._obs = obs
        return obs, info

    def step(self, action: np.ndarray):
        obs, reward, terminated, truncated, info = super().step(action)
        self._obs = obs
        return obs, reward, terminated, truncated, info

    def action(self, action: np.ndarray) -> np.ndarray:
        action = np.asarray(action, dtype=np.float64)
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action contains NaN or inf: {action.tolist()}")
        expert_action, _ = self.expert.predict(self._obs)
        return np.clip(expert_action + self.scale * np.clip(action, -1.0, 1.0), -1.0, 1.0).astype(np.float32)

    def metadata_for_loader(self) -> dict[str, Any]:
        """What ``policies.LearnedPolicy`` needs to rebuild the same action."""
        return {"residual": True, "residual_scale": self.scale, "expert": {"name": self.expert_spec, **self.expert_kwargs}}


class NullSpeedActionWrapper(gym.ActionWrapper):
    """A 1-D action: the null-space speed s along the unit null vector n of J*.

    Env action = s·n (then scaled by ν_max inside the env), so the agent explores only
    the one direction that moves the arm without moving the hand. ``Box(-1, 1, (1,))``.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def action(self, action: np.ndarray) -> np.ndarray:
        speed = float(np.clip(np.asarray(action, dtype=np.float64).reshape(-1)[0], -1.0, 1.0))
        if not np.isfinite(speed):
            raise ValueError(f"action contains NaN or inf: {action!r}")
        return (speed * self.env.unwrapped.null_vector()).astype(np.float32)


class RelativeTorqueReward(gym.Wrapper):
    """Torque reward relative to the pseudo-inverse on the same task.

    At every reset a private copy of the env replays the task with the zero action
    (pinv) and records its ``episode_torque`` T₀. The torque term then becomes
    ``−scale · torque_integral / T₀``, so an episode's torque return is −scale × (torque
    ratio to pinv): the evaluation metric itself, comparable across tasks of very
    different size. Tracking and failure terms are kept, and the new term is in
    ``info["reward_torque"]``.

    Args:
        env: a ``SpaceManipulator-v0`` env (any wrappers).
        scale: return of a pinv-equivalent episode's torque [unitless].
    """

    def __init__(self, env: gym.Env, scale: float = 100.0) -> None:
        super().__init__(env)
        base = env.unwrapped
        self.scale = float(scale)
        self._shadow = type(base)(**{**base.constructor_kwargs, "render_mode": None})
        self.pinv_torque = 1.0

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        task = self.env.unwrapped.task
        shadow_info = rollout(self._shadow, PseudoInverse(), {"q0": task.q0, "target": task.target})
        self.pinv_torque = max(float(shadow_info["episode_torque"]), 1e-9)
        info["pinv_torque"] = self.pinv_torque
        return obs, info

    def step(self, action: np.ndarray):
        obs, reward, terminated, truncated, info = self.env.step(action)
        relative = -self.scale * info["torque_integral"] / self.pinv_torque
        reward = reward - info["reward_torque"] + relative
        info = {**info, "reward_torque": relative, "pinv_torque": self.pinv_torque}
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        self._shadow.close()
        super().close()


class NullAccelerationActionWrapper(gym.Wrapper):
    """A 1-D action that *changes* the null-space speed: s ← clip(s + step·a, ±1).

    Env action = s·n. Exploration noise then perturbs the null acceleration, not the
    speed: white noise on a speed command costs large torque (the arm's null-space
    inertia is large and the env ramps each change over one agent step), while the same
    noise on its rate keeps the commanded motion smooth. ``Box(-1, 1, (1,))``; s starts
    at 0 on every reset. The integrator state s is appended to the observation (the
    agent cannot tell it apart from an expert's action otherwise).

    Args:
        env: a ``SpaceManipulator-v0`` env (any wrappers).
        step: largest change of s per agent step, in env-action units (× ν_max rad/s).
    """

    def __init__(self, env: gym.Env, step: float = 0.03) -> None:
        super().__init__(env)
        if not np.isfinite(step) or step <= 0:
            raise ValueError(f"null acceleration step must be positive, got {step!r}")
        self.step_size = float(step)
        self.speed = 0.0
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        low, high = env.observation_space.low, env.observation_space.high
        self.observation_space = gym.spaces.Box(np.append(low, -1.0).astype(np.float32),
                                                np.append(high, 1.0).astype(np.float32), dtype=np.float32)

    def _observe(self, obs: np.ndarray) -> np.ndarray:
        return append_null_speed(obs, self.speed)

    def reset(self, **kwargs: Any):
        self.speed = 0.0
        obs, info = self.env.reset(**kwargs)
        return self._observe(obs), info

    def step(self, action: np.ndarray):
        rate = np.asarray(action, dtype=np.float64).reshape(-1)[0]
        if not np.isfinite(rate):
            raise ValueError(f"action contains NaN or inf: {action!r}")
        self.speed = integrate_null_speed(self.speed, rate, self.step_size)
        env_action = (self.speed * self.env.unwrapped.null_vector()).astype(np.float32)
        obs, reward, terminated, truncated, info = self.env.step(env_action)
        return self._observe(obs), reward, terminated, truncated, info
