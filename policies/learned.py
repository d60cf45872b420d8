"""Loader for PPO agents trained by ``python -m train``, behind the shared ``Policy`` API.

A model folder holds (written by ``train``):

* ``model.zip``: the SB3 PPO model;
* ``vecnormalize.pkl``: VecNormalize statistics (observations are normalized with them);
* ``policy.json``: what the agent's action means, an :class:`policies.action_modes.ActionSpec`, e.g.
  ``{"schema_version": 1, "action_mode": "null_accel", "residual": true, "residual_scale": 1.0,
  "expert": {"name": "rns"}, "null_accel_step": 0.03, "knot_hold": 10}``.

The action is rebuilt by the same :class:`policies.action_modes.ActionDecoder` that the
training wrapper uses, so a loaded model acts exactly as it did in training.
"""

from __future__ import annotations

import json
import os
import pickle
import zipfile
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from policies.action_modes import ActionDecoder, ActionSpec
from policies.base import Policy
from policies.registry import MODEL_FILE, SHIPPED_MODEL_DIR

if TYPE_CHECKING:
    from policies.twin_rollout import ObservationNormalizer

NORMALIZE_FILE = "vecnormalize.pkl"
META_FILE = "policy.json"
DEFAULT_MODEL_DIR = SHIPPED_MODEL_DIR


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
    """A trained SB3 model, PPO or SAC (``policy.json``'s "algo"), optionally a residual on an analytic expert.

    Args:
        path: model folder or its ``model.zip``.
        device: torch device for inference.
    """

    name = "ppo"

    def __init__(self, path: str = DEFAULT_MODEL_DIR, device: str = "cpu") -> None:
        super().__init__()
        self.path = resolve_model_dir(path)  # fail fast, before the slow SB3 import
        self.meta: dict[str, Any] = {}
        meta_file = os.path.join(self.path, META_FILE)
        if os.path.isfile(meta_file):
            try:
                with open(meta_file) as f:
                    self.meta = json.load(f)
                self.spec = ActionSpec.from_json(self.meta)
            except (ValueError, TypeError) as err:  # json.JSONDecodeError is a ValueError
                raise ModelLoadError(f"bad {meta_file}: {err}") from err
        else:
            self.spec = ActionSpec()  # a bare SB3 model: joint action, no residual
        if self.spec.path_axes:  # an agent of a path mode acts in the env's mode of that name (the board's env)
            self.env_kwargs = {"action_mode": self.spec.action_mode}
        try:
            self.decoder = ActionDecoder(self.spec)
        except ValueError as err:  # e.g. an unknown residual expert
            raise ModelLoadError(f"bad {META_FILE} in {self.path}: {err}") from err
        import stable_baselines3

        algo = str(self.meta.get("algo", "ppo"))
        if algo not in ("ppo", "sac"):
            raise ModelLoadError(f"bad {META_FILE} in {self.path}: unknown algo {algo!r} (ppo or sac)")
        model_file = os.path.join(self.path, MODEL_FILE)
        if not zipfile.is_zipfile(model_file):
            raise ModelLoadError(f"{model_file} is not a valid SB3 model archive (corrupt or truncated)")
        try:
            self.model = getattr(stable_baselines3, algo.upper()).load(model_file, device=device)
        except Exception as err:  # SB3 raises many types for a bad archive
            raise ModelLoadError(f"could not load {model_file}: {type(err).__name__}: {err}") from err
        expected = ((self.spec.observation_size,), (self.spec.agent_dim,))
        found = (self.model.observation_space.shape, self.model.action_space.shape)
        if found != expected:
            raise ModelLoadError(f"{model_file} has observation/action shapes {found}, but {META_FILE} "
                                 f"({self.spec.action_mode}) implies {expected}")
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

    def reset(self, env: gym.Env) -> None:
        super().reset(env)
        self.decoder.reset(env)

    def twin_normalizer(self) -> "ObservationNormalizer":
        """The same observation normalization on arrays (for twin rollouts of this model)."""
        from policies.twin_rollout import ObservationNormalizer

        if self.obs_rms is None:
            size = self.spec.observation_size
            return ObservationNormalizer.from_stats(np.zeros(size), np.ones(size), 0.0, float("inf"))
        return ObservationNormalizer.from_stats(self.obs_rms.mean, self.obs_rms.var, self.epsilon, self.clip_obs)

    def normalize(self, observation: np.ndarray) -> np.ndarray:
        if self.obs_rms is None:
            return observation
        scaled = (observation - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.epsilon)
        return np.clip(scaled, -self.clip_obs, self.clip_obs).astype(np.float32)

    def _action(self, observation: np.ndarray) -> np.ndarray:
        agent_action = None
        if self.decoder.wants_action:  # inside a "null_knots" segment the knot is held
            agent_action, _ = self.model.predict(self.normalize(self.decoder.observe(observation)), deterministic=True)
        return self.decoder.env_action(agent_action, observation)
