"""Build envs, callbacks and the PPO model, train, and save a run folder.

A run folder (``LOG_FOLDER/ppo/NAME``) holds:

* ``model.zip``, ``vecnormalize.pkl``, ``policy.json``: the final agent, loadable with
  ``policies.make_policy("ppo:RUN")``;
* ``best/``: the same three files for the best model on the held-out eval seeds;
* ``checkpoints/``: periodic (and Ctrl-C) checkpoints with their normalization stats;
* ``config.yml`` (resolved settings), ``command.txt``, ``metadata.json`` (versions);
* ``tb/``: tensorboard logs; ``evaluations.npz``: EvalCallback's log.
"""

from __future__ import annotations

import functools
import glob
import json
import os
import platform
import re
import shlex
import sys
import time
from importlib import metadata
from typing import Any, Callable

import gymnasium as gym
import numpy as np
import torch
import yaml
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback, EvalCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecNormalize

import envs  # noqa: F401  (registers the env in this and in worker processes)
from policies import Policy, make_policy
from policies.solve_optimal import parse_seeds
from policies.learned import META_FILE, MODEL_FILE, NORMALIZE_FILE
from train.wrappers import (
    NullAccelerationActionWrapper,
    NullSpeedActionWrapper,
    NullSpeedKnotWrapper,
    RelativeTorqueReward,
    ResidualActionWrapper,
)

ACTION_MODES = ("joint", "null_speed", "null_accel", "null_knots")


class FixedSeedCycle(gym.Wrapper):
    """Reset through a fixed list of seeds, so every evaluation sees the same tasks."""

    def __init__(self, env: gym.Env, seeds: list[int]) -> None:
        super().__init__(env)
        self.seeds = list(seeds)
        self._next = 0

    def reset(self, **kwargs: Any):
        kwargs["seed"] = self.seeds[self._next % len(self.seeds)]
        self._next += 1
        return self.env.reset(**kwargs)


def package_version() -> str:
    try:
        return metadata.version("space-manipulator-rl")
    except metadata.PackageNotFoundError:
        return "0+unknown"


def env_wrapper(run: dict[str, Any]) -> Callable[[gym.Env], gym.Env] | None:
    """Action wrappers, innermost first: residual, then the 1-D null-space action.

    (The relative-torque reward sits below SB3's Monitor, in :func:`_make_env`, so that
    logged episode returns are the rewards the agent learns from.)
    """
    residual, mode = run["residual"], run["action_mode"]
    if mode not in ACTION_MODES:
        raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {mode!r}")
    if not (residual or mode != "joint"):
        return None
    expert, scale = run["residual_expert"], run["residual_scale"]

    def wrap(env: gym.Env) -> gym.Env:
        if residual:
            env = ResidualActionWrapper(env, expert=expert, scale=scale)
        if mode == "null_speed":
            env = NullSpeedActionWrapper(env)
        elif mode == "null_accel":
            env = NullAccelerationActionWrapper(env, step=run["null_accel_step"])
        elif mode == "null_knots":
            env = NullSpeedKnotWrapper(env, hold=run["knot_hold"])
        return env

    return wrap


def loader_metadata(run: dict[str, Any]) -> dict[str, Any]:
    """``policy.json``: how ``policies.LearnedPolicy`` must rebuild the env action."""
    meta: dict[str, Any] = {"residual": bool(run["residual"]), "action_mode": run["action_mode"],
                            "null_accel_step": run["null_accel_step"], "knot_hold": run["knot_hold"],
                            "env_kwargs": run["env_kwargs"],
                            "task": run["task"]}
    if run["residual"]:
        meta.update(residual_scale=run["residual_scale"], expert={"name": run["residual_expert"]})
    return meta


def reward_settings(run: dict[str, Any]) -> dict[str, Any]:
    """The :class:`RelativeTorqueReward` arguments of a run (scale 0: the env's own reward)."""
    return {"relative_reward": float(run["relative_reward"] or 0.0), "relative_baseline": run["relative_baseline"],
            "relative_per_step": bool(run["relative_per_step"]), "relative_normalizer": run["relative_normalizer"]}


def _make_env(env_id: str, relative_reward: float = 0.0, relative_baseline: str = "pinv",
              relative_per_step: bool = False, relative_normalizer: float | None = None,
              **env_kwargs: Any) -> gym.Env:
    """gym.make after registering the env (also inside a SubprocVecEnv worker), with the
    relative-torque reward when ``relative_reward`` > 0."""
    import envs  # noqa: F401

    env = gym.make(env_id, **env_kwargs)
    if not relative_reward:
        return env
    return RelativeTorqueReward(env, scale=relative_reward, baseline=relative_baseline, per_step=relative_per_step,
                                normalizer=relative_normalizer)


def make_train_env(env_id: str, run: dict[str, Any], seed: int) -> VecEnv:
    env_kwargs = {"task": run["task"], **run["env_kwargs"]}
    vec_cls = SubprocVecEnv if run["n_envs"] > 1 else DummyVecEnv
    factory = functools.partial(_make_env, env_id, **reward_settings(run))
    return make_vec_env(factory, n_envs=run["n_envs"], seed=seed, vec_env_cls=vec_cls,
                        env_kwargs=env_kwargs,
                        wrapper_class=env_wrapper(run),
                        monitor_kwargs={"info_keywords": ("episode_torque", "success")})


def make_eval_env(env_id: str, run: dict[str, Any]) -> VecEnv:
    env_kwargs = {"task": "random", **run["env_kwargs"]}
    wrap = env_wrapper(run)
    seeds = run["eval_seeds"]

    def factory() -> gym.Env:
        env = _make_env(env_id, **reward_settings(run), **env_kwargs)
        if wrap is not None:
            env = wrap(env)
        return FixedSeedCycle(env, seeds)

    return make_vec_env(factory, n_envs=1, monitor_kwargs={"info_keywords": ("episode_torque", "success")})


def save_agent(model: PPO, folder: str, run: dict[str, Any]) -> None:
    """model.zip + vecnormalize.pkl + policy.json in ``folder``."""
    os.makedirs(folder, exist_ok=True)
    model.save(os.path.join(folder, MODEL_FILE))
    vec_normalize = model.get_vec_normalize_env()
    if vec_normalize is not None:
        vec_normalize.save(os.path.join(folder, NORMALIZE_FILE))
    with open(os.path.join(folder, META_FILE), "w") as f:
        json.dump(loader_metadata(run), f, indent=1)


class SaveAgentCallback(BaseCallback):
    """On a new best evaluation, save the agent with its normalization stats."""

    def __init__(self, folder: str, run: dict[str, Any]) -> None:
        super().__init__()
        self.folder = folder
        self.run = run

    def _on_step(self) -> bool:
        save_agent(self.model, self.folder, self.run)
        return True


def resolve_resume(path: str) -> tuple[str, str | None]:
    """(model zip, VecNormalize pickle or None) for a run folder, model.zip or checkpoint zip."""
    path = os.path.abspath(os.path.expanduser(path))
    if os.path.isdir(path):
        model_file = os.path.join(path, MODEL_FILE)
        norm_file = os.path.join(path, NORMALIZE_FILE)
    elif os.path.isfile(path):
        model_file = path
        match = re.match(r"(.*)_(\d+)_steps\.zip$", os.path.basename(path))
        if match:  # CheckpointCallback naming: PREFIX_N_steps.zip + PREFIX_vecnormalize_N_steps.pkl
            norm_file = os.path.join(os.path.dirname(path), f"{match.group(1)}_vecnormalize_{match.group(2)}_steps.pkl")
        else:
            norm_file = os.path.join(os.path.dirname(path), NORMALIZE_FILE)
    else:
        raise FileNotFoundError(f"--resume path not found: {path}")
    if not os.path.isfile(model_file):
        raise FileNotFoundError(f"--resume: no model file at {model_file}")
    return model_file, norm_file if os.path.isfile(norm_file) else None


def _find_wrapper(env: gym.Env, cls: type) -> gym.Wrapper | None:
    while isinstance(env, gym.Wrapper):
        if isinstance(env, cls):
            return env
        env = env.env
    return None


def parse_seed_list(value: Any) -> list[int]:
    """Seeds from a list, an int, or text such as '100-139' or '1,5,9'."""
    if value is None or value == "":
        return []
    if isinstance(value, int):
        return [value]
    if isinstance(value, (list, tuple)):
        return [int(v) for v in value]
    return parse_seeds(str(value))


def imitation_label(env: gym.Env, expert: Policy, mode: str) -> np.ndarray:
    """The agent action [action-space shape] that makes ``env`` (the training wrappers)
    apply ``expert``'s action at the current state.

    Residual mode: (expert − residual expert) / residual scale. Then, by action mode:
    joint ν as is; "null_speed": its component along the null vector n; "null_accel":
    the clipped rate that moves the integrator's s to that speed in one step.
    """
    action = expert.predict(np.zeros(0))[0].astype(np.float64)  # analytic experts read the env state
    residual = _find_wrapper(env, ResidualActionWrapper)
    if residual is not None:
        action = (action - residual.expert.predict(residual._obs)[0]) / residual.scale
    if mode == "joint":
        return np.clip(action, -1.0, 1.0)
    speed = float(env.unwrapped.null_vector() @ action)
    if mode in ("null_speed", "null_knots"):  # a knot: the expert's speed now (segments are short)
        return np.array([np.clip(speed, -1.0, 1.0)])
    accel = _find_wrapper(env, NullAccelerationActionWrapper)
    return np.array([np.clip((speed - accel.speed) / accel.step_size, -1.0, 1.0)])


def behaviour_cloning(model: PPO, env_id: str, run: dict[str, Any], samples: int, seed: int) -> dict[str, float]:
    """Pretrain the actor's mean action to imitate ``run["bc_expert"]`` on ``samples`` states.

    States come from rollouts of the training env (same wrappers). At every state the
    label is the agent action that makes the env action equal the expert's: the expert's
    action minus the residual expert's (in residual mode), expressed in the agent's
    action mode (joint ν, null speed, or the clipped null-speed rate that reaches the
    expert's speed, which also steers a drifted integrator back). The rollouts are
    driven by that label plus Gaussian noise of ``bc_noise`` (DART), so the actor also
    sees, and learns to recover from, states slightly off the expert's path.

    Tasks: ``bc_seeds`` when given (cycled; e.g. the training tasks that an
    ``optimal`` expert has in its cache), otherwise random draws. Seeds ≥ 1000 are
    refused. VecNormalize's observation statistics are updated with the collected
    states first, so PPO starts from the normalization the actor was fitted on.
    """
    seeds = parse_seed_list(run.get("bc_seeds"))
    if any(s >= 1000 for s in seeds):
        raise ValueError("bc_seeds must be training seeds below 1000 (1000+ are evaluation seeds)")
    expert = make_policy(run["bc_expert"], **dict(run.get("bc_expert_kwargs") or {}))
    wrap = env_wrapper(run)
    env = _make_env(env_id, **reward_settings(run), task=run["task"], **run["env_kwargs"])
    env = wrap(env) if wrap is not None else env
    mode = run["action_mode"]
    noise = float(run.get("bc_noise") or 0.0)
    rng = np.random.default_rng(seed)

    def reset(episode: int) -> np.ndarray:
        options = {"seed": seeds[episode % len(seeds)]} if seeds else ({"seed": seed + 10_000} if episode == 0 else {})
        obs, _ = env.reset(**options)
        expert.reset(env)
        return obs

    observations, targets = [], []
    episode = episode_start = 0
    obs = reset(episode)
    while len(observations) < samples:
        target = imitation_label(env, expert, mode)
        observations.append(obs)
        targets.append(target)
        drive = np.clip(target + rng.normal(0.0, noise, target.shape), -1.0, 1.0) if noise else target
        obs, _, terminated, truncated, _ = env.step(drive.astype(np.float32))
        if terminated or truncated:
            episode += 1
            episode_start = len(observations)
            obs = reset(episode)
    env.close()
    raw = np.asarray(observations, dtype=np.float32)
    vec_normalize = model.get_vec_normalize_env()
    if vec_normalize is not None and vec_normalize.norm_obs:
        vec_normalize.obs_rms.update(raw)
        raw = vec_normalize.normalize_obs(raw)
    obs_t = torch.as_tensor(raw, device=model.device)
    target_t = torch.as_tensor(np.asarray(targets, dtype=np.float32), device=model.device)
    optimizer = torch.optim.Adam(model.policy.parameters(), lr=float(run.get("bc_learning_rate", 1e-3)))
    losses = []
    generator = torch.Generator().manual_seed(seed)
    for _ in range(int(run.get("bc_epochs", 30))):
        order = torch.randperm(len(obs_t), generator=generator)
        for start in range(0, len(obs_t), 256):
            idx = order[start:start + 256]
            mean = model.policy.get_distribution(obs_t[idx]).distribution.mean
            loss = torch.nn.functional.mse_loss(mean, target_t[idx])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            losses.append(loss.item())
    return {"bc_samples": float(len(obs_t)), "bc_episodes": float(episode + (len(observations) > episode_start)),
            "bc_final_loss": float(np.mean(losses[-10:])), "bc_target_mean_square": float((target_t**2).mean())}


def train(args, run: dict[str, Any], ppo_kwargs: dict[str, Any]) -> str:
    """Train one agent; returns the run folder."""
    name = args.name or _next_run_name(os.path.join(args.log_folder, "ppo"), args.env)
    folder = os.path.join(args.log_folder, "ppo", name)
    os.makedirs(folder, exist_ok=True)
    started = time.time()
    with open(os.path.join(folder, "config.yml"), "w") as f:
        yaml.safe_dump({"run": run, "ppo": ppo_kwargs, "seed": args.seed, "env": args.env}, f, sort_keys=False)
    with open(os.path.join(folder, "command.txt"), "w") as f:
        f.write(shlex.join([sys.executable, "-m", "train", *sys.argv[1:]]) + "\n")
    meta = {"package_version": package_version(), "python": platform.python_version(),
            "torch": torch.__version__, "stable_baselines3": metadata.version("stable-baselines3"),
            "gymnasium": gym.__version__, "mujoco": metadata.version("mujoco"), "started": time.ctime(started),
            "resumed_from": args.resume, "seed": args.seed}

    venv = make_train_env(args.env, run, args.seed)
    norm = dict(run["normalize"] or {})
    tensorboard = args.tensorboard or os.path.join(folder, "tb")
    if args.resume:
        model_file, norm_file = resolve_resume(args.resume)
        if norm_file is not None:
            venv = VecNormalize.load(norm_file, venv)
            venv.training = True
        elif norm:
            venv = VecNormalize(venv, **norm)
        try:
            model = PPO.load(model_file, env=venv, device=args.device, tensorboard_log=tensorboard)
        except Exception as err:
            venv.close()
            raise ValueError(f"--resume: could not load {model_file}: {type(err).__name__}: {err}") from err
        meta["resumed_at_timesteps"] = int(model.num_timesteps)
    else:
        if norm:
            venv = VecNormalize(venv, **norm)
        kwargs = dict(ppo_kwargs)
        policy = kwargs.pop("policy", "MlpPolicy")
        model = PPO(policy, venv, seed=args.seed, device=args.device, tensorboard_log=tensorboard,
                    verbose=args.verbose, **kwargs)
        if run["bc_warmstart"] > 0:
            meta.update(behaviour_cloning(model, args.env, run, run["bc_warmstart"], args.seed))

    callbacks: list[BaseCallback] = []
    n_envs = run["n_envs"]
    if args.save_freq > 0:
        callbacks.append(CheckpointCallback(max(args.save_freq // n_envs, 1), os.path.join(folder, "checkpoints"),
                                            save_vecnormalize=True))
    eval_env = None
    if args.eval_freq > 0:
        eval_env = make_eval_env(args.env, run)
        if isinstance(venv, VecNormalize):
            eval_env = VecNormalize(eval_env, training=False, norm_reward=False,
                                    **{k: v for k, v in norm.items() if k in ("clip_obs", "epsilon")})
        callbacks.append(EvalCallback(eval_env, callback_on_new_best=SaveAgentCallback(os.path.join(folder, "best"), run),
                                      n_eval_episodes=len(run["eval_seeds"]), eval_freq=max(args.eval_freq // n_envs, 1),
                                      log_path=folder, deterministic=True, verbose=args.verbose))
    interrupted = False
    try:
        if run["n_timesteps"] > 0:  # 0: imitation only (validated in train.config)
            model.learn(total_timesteps=run["n_timesteps"], callback=CallbackList(callbacks),
                        reset_num_timesteps=not args.resume, progress_bar=not args.no_progress_bar,
                        tb_log_name="PPO")
    except KeyboardInterrupt:
        interrupted = True
        checkpoint = os.path.join(folder, "checkpoints", f"interrupted_{model.num_timesteps}_steps")
        save_agent(model, checkpoint, run)
        print(f"\nInterrupted: checkpoint saved to {checkpoint}", file=sys.stderr)
    save_agent(model, folder, run)
    meta.update(finished=time.ctime(), wall_seconds=round(time.time() - started, 1),
                num_timesteps=int(model.num_timesteps), interrupted=interrupted)
    with open(os.path.join(folder, "metadata.json"), "w") as f:
        json.dump(meta, f, indent=1)
    venv.close()
    if eval_env is not None:
        eval_env.close()
    if interrupted:
        raise KeyboardInterrupt
    return folder


def _next_run_name(root: str, env_id: str) -> str:
    existing = [int(m.group(1)) for p in glob.glob(os.path.join(root, f"{env_id}_*"))
                if (m := re.search(r"_(\d+)$", p))]
    return f"{env_id}_{max(existing, default=0) + 1}"
