"""Torques replayed open loop in ``SpaceManipulator-v0``'s MuJoCo model, measured by the env's own rules.

Every torque the limit reports is MuJoCo's: :func:`replay_torques` holds τ_k [N·m] over the ticks of
interval k, lets MuJoCo integrate each tick (``mj_step``, the MJCF's RK4), and counts the torque MuJoCo
applied (``data.actuator_force``) and the hand error at every tick's end against the env's reference
(``env.profile``), as the env's controller does; success is ``envs.rules.is_success`` with the env's
settings, divergence ``envs.rules.is_diverged``.

The replay drives the env's ``model``/``data`` directly after ``env.reset`` (the env's task, plant and
reference); the env's null-speed action is untouched. Its bookkeeping (``t``, ``episode_torque``) is not
advanced: reset the env before stepping it again.

:func:`record_policy` runs a policy through the env and keeps MuJoCo's state at every agent step: the
OCP's warm starts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from envs import rules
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


def replay_torques(env: gym.Env, torques: np.ndarray, options: dict[str, Any]) -> ReplayResult:
    """Reset ``env`` to the task ``options`` and apply ``torques`` [N, 3] (N·m) open loop, τ_k held over
    interval k (``duration / N``); the episode measured in MuJoCo by the env's rules."""
    base = unwrap(env)
    torques = np.asarray(torques, dtype=float)
    if torques.ndim != 2 or torques.shape[1] != 3 or not np.all(np.isfinite(torques)):
        raise ValueError(f"torques must be a finite [N, 3] array, got shape {torques.shape}")
    env.reset(options=options)
    s = base.settings
    model, data = base.model, base.data
    n_ticks = ticks_per_interval(env, len(torques))
    dt = s.control_dt
    warnings0 = int(data.warning.number.sum())
    total = peak = max_error = error = 0.0
    diverged = False
    states = [np.r_[data.qpos, data.qvel]]
    tick = 0
    for tau in torques:
        data.ctrl[:] = tau
        for _ in range(n_ticks):
            mujoco.mj_step(model, data, base.n_substeps)
            tick += 1
            force = data.actuator_force
            total += float(np.abs(force).sum()) * dt
            peak = max(peak, float(np.abs(force).max()))
            rx, ry, _, _ = base.profile.at(tick * dt)
            hx, hy = data.site_xpos[base.hand_site, :2]
            error = math.hypot(rx - hx, ry - hy)
            max_error = max(max_error, error)
            if (rules.is_diverged(error, s.divergence_error) or int(data.warning.number.sum()) != warnings0
                    or not np.all(np.isfinite(data.qvel))):
                diverged = True
                break
        states.append(np.r_[data.qpos, data.qvel])
        if diverged:
            break
    base.invalidate_caches()
    success = rules.is_success(not diverged, error, max_error, s.success_final_error, s.success_max_error)
    return ReplayResult(episode_torque=total, peak_torque=peak, max_error=max_error, final_error=error,
                        success=bool(success), diverged=diverged, states=np.array(states))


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
