"""Torques replayed open loop in ``SpaceManipulator-v0``'s MuJoCo model, measured by the env's own rules.

Every torque the limit reports is MuJoCo's: :func:`replay_torques` steps the env in its ``torque``
action mode, which holds τ_k [N·m] over the ticks of interval k, lets MuJoCo integrate each tick
(``mj_step``, the MJCF's RK4), and counts the torque MuJoCo applied (``data.actuator_force``) and the hand
error at every tick's end against the env's reference, as the env's controller does; success and
divergence are the env's (``envs.rules``).

:func:`record_policy` runs a policy through the env and keeps MuJoCo's state at every agent step: the
OCP's warm starts.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from policies.base import Policy, unwrap


@dataclass(frozen=True)
class ReplayResult:
    """A torque sequence's episode in MuJoCo.

    Attributes:
        episode_torque: ∫Σ|τᵢ|dt [N·m·s] of MuJoCo's applied torque; peak_torque: max |τᵢ| [N·m].
        max_error: the largest hand error at the ticks' ends [m]; final_error: at t = T [m].
        success, diverged: the env's rules (``envs.rules.is_success``, ``is_diverged``).
        states: [N + 1, 12] MuJoCo's (qpos, qvel) at the intervals' ends (the first: the start).
    """

    episode_torque: float
    peak_torque: float
    max_error: float
    final_error: float
    success: bool
    diverged: bool
    states: np.ndarray

    def as_dict(self) -> dict[str, Any]:
        return {"episode_torque": self.episode_torque, "peak_torque": self.peak_torque,
                "max_error": self.max_error, "final_error": self.final_error, "success": self.success,
                "diverged": self.diverged}


def ticks_per_interval(env: gym.Env, n_intervals: int) -> int:
    """Control ticks per OCP interval when the episode is cut into ``n_intervals`` equal intervals.

    Raises:
        ValueError: unless ``n_intervals`` divides the episode's agent steps (the torque changes only at
            agent steps, so that the env's agent could command it).
    """
    base = unwrap(env)
    n_steps = base.settings.n_steps
    if n_intervals < 1 or n_steps % n_intervals:
        raise ValueError(f"the number of intervals ({n_intervals}) must divide the episode's {n_steps} agent steps")
    return (n_steps // n_intervals) * base.settings.n_ticks


_TORQUE_ENVS: dict[Any, gym.Env] = {}


def torque_env(env: gym.Env) -> gym.Env:
    """A ``SpaceManipulator-v0`` of ``env``'s settings in ``action_mode="torque"`` (``env`` itself if it is one),
    one per settings and process."""
    base = unwrap(env)
    if base.torque_mode:
        return env
    settings = base.settings.replace(action_mode="torque")
    if settings not in _TORQUE_ENVS:
        import envs

        _TORQUE_ENVS[settings] = gym.make(envs.ENV_ID, settings=settings)
    return _TORQUE_ENVS[settings]


def replay_torques(env: gym.Env, torques: np.ndarray, options: dict[str, Any]) -> ReplayResult:
    """Apply ``torques`` [N, 3] (N·m) open loop on the task ``options``, τ_k held over interval k
    (``duration / N``), through the env's ``torque`` action mode (:func:`torque_env`); the episode measured
    by the env (its ``episode_torque``, errors and success)."""
    torques = np.asarray(torques, dtype=float)
    if torques.ndim != 2 or torques.shape[1] != 3 or not np.all(np.isfinite(torques)):
        raise ValueError(f"torques must be a finite [N, 3] array, got shape {torques.shape}")
    steps_per_interval = ticks_per_interval(env, len(torques)) // unwrap(env).settings.n_ticks
    replay = torque_env(env)
    base = unwrap(replay)
    replay.reset(options=options)
    states = [np.r_[base.data.qpos, base.data.qvel]]
    info: dict[str, Any] = {}
    for tau in torques:
        for _ in range(steps_per_interval):
            _, _, terminated, truncated, info = replay.step(tau / base.torque_scales)
            if terminated:
                break
        states.append(np.r_[base.data.qpos, base.data.qvel])
        if terminated:
            break
    diverged = bool(info["diverged"])
    return ReplayResult(episode_torque=float(base.episode_torque), peak_torque=float(base.episode_peak_torque),
                        max_error=float(base.max_hand_error), final_error=float(info["hand_error"]),
                        success=bool(info.get("success", False)), diverged=diverged, states=np.array(states))


def record_policy(env: gym.Env, policy: Policy, options: dict[str, Any]) -> tuple[np.ndarray, dict[str, Any]]:
    """One episode of ``policy`` on the task ``options``: MuJoCo's (qpos, qvel) [n_steps + 1, 12] at every agent
    step (the first: the start) and the env's final info."""
    obs, _ = env.reset(options=options)
    base = unwrap(env)
    policy.reset(env)
    states = [np.r_[base.data.qpos, base.data.qvel]]
    while True:
        action, _ = policy.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        states.append(np.r_[base.data.qpos, base.data.qvel])
        if terminated or truncated:
            return np.array(states), info
