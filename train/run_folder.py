"""What a run folder (``LOG_FOLDER/ppo/NAME``) holds, and how ``--resume`` finds its parts.

* ``model.zip``, ``vecnormalize.pkl``, ``policy.json``: the final agent, loadable with
  ``policies.make_policy("ppo:RUN")``;
* ``best/``: the same three files for the best model on the held-out eval seeds;
* ``checkpoints/``: periodic (and Ctrl-C) checkpoints with their normalization stats;
* ``config.yml`` (the settings, :class:`train.config.RunConfig`), ``command.txt`` (one line
  per invocation), ``metadata.json`` (versions, timings, stage metrics; earlier
  invocations under ``history``);
* ``tb/``: tensorboard logs; ``evaluations.npz``: EvalCallback's log.
"""

from __future__ import annotations

import json
import os
import platform
import re
import shlex
import sys
import time
from importlib import metadata
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

from policies.learned import META_FILE, MODEL_FILE, NORMALIZE_FILE
from train.config import RunConfig

METADATA_FILE = "metadata.json"
EVALUATIONS_FILE = "evaluations.npz"


def resume_files(path: str) -> tuple[str, str | None]:
    """(model zip, VecNormalize pickle or None) for a run folder, model.zip or checkpoint zip."""
    path = os.path.abspath(os.path.expanduser(path))
    if os.path.isdir(path):
        model_file = os.path.join(path, MODEL_FILE)
        norm_file = os.path.join(path, NORMALIZE_FILE)
    else:
        model_file = path
        match = re.match(r"(.*)_(\d+)_steps\.zip$", os.path.basename(path))
        if match:  # CheckpointCallback naming: PREFIX_N_steps.zip + PREFIX_vecnormalize_N_steps.pkl
            norm_file = os.path.join(os.path.dirname(path), f"{match.group(1)}_vecnormalize_{match.group(2)}_steps.pkl")
        else:
            norm_file = os.path.join(os.path.dirname(path), NORMALIZE_FILE)
    if not os.path.isfile(model_file):
        raise FileNotFoundError(f"--resume: no model file at {model_file}")
    return model_file, norm_file if os.path.isfile(norm_file) else None


def save_agent(model: PPO, folder: str, cfg: RunConfig) -> None:
    """model.zip + vecnormalize.pkl + policy.json in ``folder``."""
    os.makedirs(folder, exist_ok=True)
    model.save(os.path.join(folder, MODEL_FILE))
    vec_normalize = model.get_vec_normalize_env()
    if vec_normalize is not None:
        vec_normalize.save(os.path.join(folder, NORMALIZE_FILE))
    with open(os.path.join(folder, META_FILE), "w") as f:
        json.dump({**cfg.action_spec().to_json(), "env_kwargs": cfg.env.kwargs, "task": cfg.env.task,
                   "algo": cfg.algo.name}, f, indent=1)


class SaveAgentCallback(BaseCallback):
    """On a new best evaluation, save the agent with its normalization stats."""

    def __init__(self, folder: str, cfg: RunConfig) -> None:
        super().__init__()
        self.folder = folder
        self.cfg = cfg

    def _on_step(self) -> bool:
        save_agent(self.model, self.folder, self.cfg)
        return True


def continue_evaluations(callback: EvalCallback, folder: str, up_to_timesteps: int) -> None:
    """Carry a resumed run's earlier EvalCallback log (up to the resumed step) into ``callback``,
    so ``evaluations.npz`` keeps the whole curve and ``best/`` is replaced only by a better model."""
    path = os.path.join(folder, EVALUATIONS_FILE)
    if not os.path.isfile(path):
        return
    with np.load(path) as log:
        keep = log["timesteps"] <= up_to_timesteps
        callback.evaluations_timesteps = log["timesteps"][keep].tolist()
        callback.evaluations_results = log["results"][keep].tolist()
        callback.evaluations_length = log["ep_lengths"][keep].tolist()
        if "successes" in log.files:
            callback.evaluations_successes = log["successes"][keep].tolist()
        if hasattr(callback, "continue_from"):  # train.evaluation.TorqueEvalCallback: the torque ratios
            callback.continue_from({key: log[key] for key in log.files}, keep)
    if callback.evaluations_results:
        callback.best_mean_reward = float(max(np.mean(r) for r in callback.evaluations_results))


def write_header(folder: str, cfg: RunConfig) -> None:
    """``config.yml`` and one more line of ``command.txt``."""
    os.makedirs(folder, exist_ok=True)
    cfg.save(folder)
    with open(os.path.join(folder, "command.txt"), "a") as f:
        f.write(shlex.join(["python", "-m", "train", *sys.argv[1:]]) + "\n")


def package_version() -> str:
    try:
        return metadata.version("space-manipulator-rl")
    except metadata.PackageNotFoundError:
        return "0+unknown"


def start_metadata(cfg: RunConfig, resumed_from: str | None) -> dict[str, Any]:
    """This invocation's metadata: versions, seed, start time (finished by :func:`finish_metadata`)."""
    return {"package_version": package_version(), "python": platform.python_version(), "torch": torch.__version__,
            "stable_baselines3": metadata.version("stable-baselines3"), "gymnasium": gym.__version__,
            "mujoco": metadata.version("mujoco"), "started": time.ctime(), "start_time": time.time(),
            "resumed_from": resumed_from, "seed": cfg.run.seed}


def finish_metadata(folder: str, meta: dict[str, Any], model: PPO, interrupted: bool) -> None:
    """Write ``metadata.json``: this invocation's record, with earlier ones (resumes) under ``history``."""
    meta = dict(meta)
    started = meta.pop("start_time")
    meta.update(finished=time.ctime(), wall_seconds=round(time.time() - started, 1),
                num_timesteps=int(model.num_timesteps), interrupted=interrupted)
    path = os.path.join(folder, METADATA_FILE)
    if meta.get("resumed_from") and os.path.isfile(path):
        with open(path) as f:
            earlier = json.load(f)
        meta["history"] = [*earlier.pop("history", []), earlier]
    with open(path, "w") as f:
        json.dump(meta, f, indent=1)
