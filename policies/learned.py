"""Loader for PPO agents trained by ``python -m train``, behind the shared ``Policy`` API.

A model folder holds (written by ``train``):

* ``model.zip``: the SB3 PPO model;
* ``vecnormalize.pkl``: VecNormalize statistics (observations are normalized with them);
* ``policy.json``: how the action was built during training, e.g.
  ``{"residual": true, "residual_scale": 0.5, "expert": {"name": "dme"}, "action_mode": "null_accel"}``.

``action_mode`` "null_speed": the PPO output is a 1-D null-space speed s and the action
is s·n (``train.wrappers.NullSpeedActionWrapper``); "null_accel": the output changes s
by ``null_accel_step`` per step (``train.wrappers.NullAccelerationActionWrapper``); with
``residual`` the env action is expert action + residual_scale · that.
"""

from __future__ import annotations

import json
import os
import pickle
import zipfile
from typing import Any

import gymnasium as gym
import numpy as np

from policies.base import Policy

MODEL_FILE = "model.zip"
NORMALIZE_FILE = "vecnormalize.pkl"
META_FILE = "policy.json"
DEFAULT_MODEL_DIR = os.path.join(os.path.dirname(__file__), "pretrained", "ppo")


def integrate_null_speed(speed: float, rate: float, step: float) -> float:
    """s ← clip(s + step·clip(rate), ±1): the null-speed integrator of the "null_accel" action mode."""
    return float(np.clip(speed + step * np.clip(rate, -1.0, 1.0), -1.0, 1.0))


def knot_speed(start: float, knot: float, i: int, hold: int) -> float:
    """Null speed at env step i (1…hold) of a segment ramping linearly from ``start`` to ``knot``
    (the "null_knots" action mode)."""
    return start + (knot - start) * i / hold


def append_null_speed(observation: np.ndarray, speed: float) -> np.ndarray:
    """The "null_accel" observation: the env's observation plus the integrator state s."""
    return np.append(observation, np.float32(speed)).astype(np.float32)


class ModelLoadError(ValueError):
    """A model path is missing, incomplete or corrupt."""


def resolve_model_dir(path: str) -> str:
    """Accept a folder or a ``model.zip`` inside one; return the folder."""
    path = os.path.abspath(os.path.expanduser(path))
    if os.path.isfile(path) and path.endswith(".zip"):
        path = os.path.dirname(path)
    if not os.path.isdir(path):
        raise FileNotFoundError(f"model path not found: {path}")
    if not os.path.isfile(os.path.join(path, MODEL_FILE)):
        raise FileNotFoundError(f"no {MODEL_FILE} in model folder {path}")
    return path


class LearnedPolicy(Policy):
    """A trained SB3 PPO model (optionally a residual on an analytic expert).

    Args:
        path: model folder or its ``model.zip``.
        device: torch device for inference.
    """

    name = "ppo"

    def __init__(self, path: str = DEFAULT_MODEL_DIR, device: str = "cpu") -> None:
        super().__init__()
        self.path = resolve_model_dir(path)  # fail fast, before the slow SB3 import
        from stable_baselines3 import PPO

        model_file = os.path.join(self.path, MODEL_FILE)
        if not zipfile.is_zipfile(model_file):
            raise ModelLoadError(f"{model_file} is not a valid SB3 model archive (corrupt or truncated)")
        try:
            self.model = PPO.load(model_file, device=device)
        except Exception as err:  # SB3 raises many types for a bad archive
            raise ModelLoadError(f"could not load {model_file}: {type(err).__name__}: {err}") from err
        self.obs_rms = None
        self.clip_obs = np.inf
        self.epsilon = 1e-8
        norm_file = os.path.join(self.path, NORMALIZE_FILE)
        if os.path.isfile(norm_file):
            try:
                with open(norm_file, "rb") as f:
                    normalizer = pickle.load(f)
            except Exception as err:
                raise ModelLoadError(f"could not read normalization statistics {norm_file}: {err}") from err
            if normalizer.norm_obs:
                self.obs_rms = normalizer.obs_rms
                self.clip_obs = normalizer.clip_obs
                self.epsilon = normalizer.epsilon
        self.meta: dict[str, Any] = {}
        meta_file = os.path.join(self.path, META_FILE)
        if os.path.isfile(meta_file):
            with open(meta_file) as f:
                self.meta = json.load(f)
        self.residual = bool(self.meta.get("residual", False))
        self.action_mode = str(self.meta.get("action_mode", "joint"))
        self.null_accel_step = float(self.meta.get("null_accel_step", 0.03))
        self.null_speed = 0.0
        self.knot_hold = int(self.meta.get("knot_hold", 10))
        self._knot = (0.0, 0.0)  # (segment start speed, knot) of the "null_knots" mode
        self.residual_scale = float(self.meta.get("residual_scale", 1.0))
        self.expert: Policy | None = None
        if self.residual:
            from policies import make_policy

            expert_spec = dict(self.meta.get("expert", {"name": "dme"}))
            self.expert = make_policy(expert_spec.pop("name"), **expert_spec)

    def reset(self, env: gym.Env) -> None:
        super().reset(env)
        self.null_speed = 0.0
        self._knot = (0.0, 0.0)
        if self.expert is not None:
            self.expert.reset(env)

    def normalize(self, observation: np.ndarray) -> np.ndarray:
        if self.obs_rms is None:
            return observation
        scaled = (observation - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.epsilon)
        return np.clip(scaled, -self.clip_obs, self.clip_obs).astype(np.float32)

    def _action(self, observation: np.ndarray) -> np.ndarray:
        if self.action_mode == "null_knots":  # as train.wrappers.NullSpeedKnotWrapper
            action = self._knot_action(observation)
        else:
            action = self._step_action(observation)
        if self.expert is not None:
            # float32 first, as the training wrappers hand the residual wrapper a float32 action
            action = np.asarray(action, dtype=np.float32).astype(np.float64)
            expert_action, _ = self.expert.predict(observation)
            action = expert_action + self.residual_scale * np.clip(action, -1.0, 1.0)
        return action

    def _knot_action(self, observation: np.ndarray) -> np.ndarray:
        env = self._bound_env()
        phase = env.step_count % self.knot_hold
        if phase == 0:  # a new segment: the model picks its knot
            knot, _ = self.model.predict(self.normalize(append_null_speed(observation, self.null_speed)),
                                         deterministic=True)
            self._knot = (self.null_speed, float(np.clip(np.asarray(knot).reshape(-1)[0], -1.0, 1.0)))
        self.null_speed = knot_speed(*self._knot, phase + 1, self.knot_hold)
        return self.null_speed * env.null_vector()

    def _step_action(self, observation: np.ndarray) -> np.ndarray:
        agent_obs = append_null_speed(observation, self.null_speed) if self.action_mode == "null_accel" else observation
        action, _ = self.model.predict(self.normalize(agent_obs), deterministic=True)
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if self.action_mode == "null_speed":  # as train.wrappers.NullSpeedActionWrapper
            action = float(np.clip(action[0], -1.0, 1.0)) * self._bound_env().null_vector()
        elif self.action_mode == "null_accel":  # as train.wrappers.NullAccelerationActionWrapper
            self.null_speed = integrate_null_speed(self.null_speed, action[0], self.null_accel_step)
            action = self.null_speed * self._bound_env().null_vector()
        return action
