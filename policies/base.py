"""The interface every policy of this project shares.

Policies follow Stable-Baselines3's ``predict`` signature, so an SB3 model and an
analytic controller can be scored by the same loop::

    policy.reset(env)                 # bind to the (unwrapped) env at episode start
    action, state = policy.predict(obs, state=None, episode_start=None, deterministic=True)

``action`` is an action of ``SpaceManipulator-v0``: ν/ν_max [3], clipped to [−1, 1] (in the ``path`` modes the
env's [5] or [4]: a null-space law's path action is zero there, which is the default mode bit for bit).
Policies read the bound env through its public accessors only (listed in the env's
docstring, "State for policies"): analytic ones read the state (``terms()``,
``axis_sensitivity()``, ...); learned ones read the observation, and those whose action
is a speed along the null vector also ``null_vector()`` and ``step_count``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, Callable

import gymnasium as gym
import numpy as np

from envs import kernel
from envs.space_manipulator import SpaceManipulatorEnv


def unwrap(env: gym.Env) -> SpaceManipulatorEnv:
    """The ``SpaceManipulatorEnv`` under any wrappers."""
    base = getattr(env, "unwrapped", env)
    if not isinstance(base, SpaceManipulatorEnv):
        raise TypeError(f"expected a SpaceManipulator-v0 env, got {type(base).__name__}")
    return base


class Policy(ABC):
    """Base class: SB3-style ``predict`` plus ``reset(env)`` at each episode start.

    Attributes:
        name: short identifier used on the scoreboard.
        clip_count: actions that had to be clipped to [−1, 1] so far.
        action_count: actions produced so far.
    """

    name: str = "policy"

    def __init__(self) -> None:
        self.env: SpaceManipulatorEnv | None = None
        self.clip_count = 0
        self.action_count = 0

    def reset(self, env: gym.Env) -> None:
        """Bind to ``env`` (any wrapper around ``SpaceManipulatorEnv``) for a new episode."""
        self.env = unwrap(env)

    @abstractmethod
    def _action(self, observation: np.ndarray) -> np.ndarray:
        """Unclipped action [3] for the current state."""

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """SB3-compatible prediction for one (unbatched) observation [31] (35 in the ``path`` modes): the action
        [3] float32, clipped ([3 + path components] in the ``path`` modes, the env's action space)."""
        raw = self._action(observation)
        size = 3 if self.env is None else self.env.action_space.shape[0]
        if not (type(raw) is np.ndarray and raw.shape == (size,)):
            raw = np.asarray(raw, dtype=np.float64).reshape(-1)
            if raw.shape == (3,) and size > 3:  # a null-space law in a path mode: no correction, the card mode's own
                raw = np.concatenate([raw, np.zeros(size - 3)])
            raw = raw.reshape(size)
        action = np.empty(size, dtype=np.float32)
        status = kernel.checked_action(raw, 1.0, np.empty(3), action)  # the env's own clip, one compiled call
        if status < 0:
            raise FloatingPointError(f"{self.name} produced a non-finite action {raw.tolist()}")
        self.action_count += 1
        self.clip_count += status
        return action, state

    def _bound_env(self) -> SpaceManipulatorEnv:
        if self.env is None:
            raise RuntimeError(f"{self.name}: call reset(env) before predict()")
        return self.env

    def __getstate__(self) -> dict[str, Any]:
        # The bound env holds MuJoCo handles; a worker binds its own with reset(env).
        state = self.__dict__.copy()
        state["env"] = None
        return state


def rollout(env: gym.Env, policy: Policy, options: dict[str, Any],
            on_step: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """One episode on the env's task given by ``options`` (``{}``: the env's own draw); final info.

    ``on_step`` is called with every step's info (e.g. to record per-step torque).
    """
    obs, _ = env.reset(options=options)
    policy.reset(env)
    while True:
        action, _ = policy.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        if on_step is not None:
            on_step(info)
        if terminated or truncated:
            return info
