"""Command line and hyperparameter resolution for ``python -m train`` (rl-zoo3 conventions)."""

from __future__ import annotations

import argparse
import ast
import os
from typing import Any

import yaml

DEFAULT_CONFIG = os.path.join(os.path.dirname(__file__), "configs", "ppo.yml")
#: Keys of a config block that configure the run, not ``stable_baselines3.PPO``.
RUN_KEYS = ("n_timesteps", "n_envs", "task", "residual", "residual_expert", "residual_scale", "bc_warmstart",
            "bc_expert", "normalize", "env_kwargs", "eval_seeds", "action_mode", "null_accel_step", "relative_reward",
            "relative_baseline", "relative_per_step", "relative_normalizer", "knot_hold",
            "bc_expert_kwargs", "bc_seeds", "bc_noise", "bc_epochs", "bc_learning_rate")
DEFAULT_RUN = {"n_timesteps": 100_000, "n_envs": 1, "task": "random", "residual": False, "residual_expert": "dme",
               "residual_scale": 0.5, "bc_warmstart": 0, "bc_expert": "dme",
               "normalize": {"norm_obs": True, "norm_reward": True}, "env_kwargs": {},
               "eval_seeds": list(range(900, 910)), "action_mode": "joint", "null_accel_step": 0.03,
               "relative_reward": 0.0, "relative_baseline": "pinv", "relative_per_step": False,
               "relative_normalizer": None, "knot_hold": 10, "bc_expert_kwargs": {}, "bc_seeds": [], "bc_noise": 0.0,
               "bc_epochs": 30, "bc_learning_rate": 1e-3}


def parse_value(text: str) -> Any:
    """'3' → 3, '0.5' → 0.5, 'true' → True, '[1, 2]' → [1, 2], anything else stays a string."""
    lowered = text.strip().lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    if lowered in ("none", "null"):
        return None
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


class KeyValueAction(argparse.Action):
    """Collect ``k:v`` pairs into a dict, as rl-zoo3's ``--env-kwargs`` does."""

    def __call__(self, parser, namespace, values, option_string=None):
        out = dict(getattr(namespace, self.dest) or {})
        for item in values:
            key, sep, value = item.partition(":")
            if not sep or not key:
                parser.error(f"{option_string} expects key:value pairs, got {item!r}")
            out[key] = parse_value(value)
        setattr(namespace, self.dest, out)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m train",
                                description="Train PPO on SpaceManipulator-v0 to cut joint torque.")
    p.add_argument("--algo", default="ppo", choices=["ppo"], help="RL algorithm (only PPO)")
    p.add_argument("--env", default="SpaceManipulator-v0", help="environment id")
    p.add_argument("-n", "--timesteps", type=int, default=None, help="timesteps to train in this run (config: n_timesteps)")
    p.add_argument("--seed", type=int, default=0, help="random seed (must be < 1000: evaluation seeds are 1000+)")
    p.add_argument("--n-envs", type=int, default=None, help="parallel envs; SubprocVecEnv when > 1")
    p.add_argument("--task", choices=["reference", "random"], default=None, help="training task")
    p.add_argument("--env-kwargs", nargs="+", action=KeyValueAction, default={}, metavar="K:V",
                   help="extra env keyword arguments")
    p.add_argument("--hyperparams", "-params", nargs="+", action=KeyValueAction, default={}, metavar="K:V",
                   help="override PPO hyperparameters")
    p.add_argument("--config", default=DEFAULT_CONFIG, help="YAML of hyperparameters (default: train/configs/ppo.yml)")
    p.add_argument("-f", "--log-folder", default="logs", help="where run folders go")
    p.add_argument("-tb", "--tensorboard", default=None, help="tensorboard log folder (default: RUN/tb)")
    p.add_argument("--eval-freq", type=int, default=20_000, help="evaluate every N total env steps (≤ 0: never)")
    p.add_argument("--save-freq", type=int, default=50_000, help="checkpoint every N total env steps (≤ 0: never)")
    p.add_argument("--resume", default=None, metavar="PATH", help="continue from a run folder, model.zip or checkpoint zip")
    p.add_argument("--residual", action="store_true", default=None,
                   help="learn a residual on top of the expert (ResidualActionWrapper)")
    p.add_argument("--residual-expert", default=None, help="expert for --residual (default from config)")
    p.add_argument("--bc-warmstart", type=int, default=None, metavar="N",
                   help="imitate the expert for N samples before PPO")
    p.add_argument("--name", default=None, help="run folder name (default: ENV_N)")
    p.add_argument("--device", default="cpu", help="torch device")
    p.add_argument("--no-progress-bar", action="store_true", help="disable the progress bar")
    p.add_argument("-v", "--verbose", type=int, default=1)
    return p


def load_config(path: str, env_id: str) -> dict[str, Any]:
    """The config block for ``env_id`` from a YAML file (falls back to a 'default' block)."""
    if not os.path.isfile(path):
        raise FileNotFoundError(f"config file not found: {path}")
    with open(path) as f:
        data = yaml.safe_load(f) or {}
    if not isinstance(data, dict):
        raise ValueError(f"config {path} must be a mapping of env id to hyperparameters")
    block = data.get(env_id, data.get("default"))
    if block is None:
        raise ValueError(f"config {path} has no block for {env_id!r} (and no 'default')")
    return dict(block)


def resolve(args: argparse.Namespace) -> tuple[dict[str, Any], dict[str, Any]]:
    """(run settings, PPO kwargs) from config file plus command-line overrides."""
    block = load_config(args.config, args.env)
    run = {**DEFAULT_RUN, **{k: block.pop(k) for k in list(block) if k in RUN_KEYS}}
    if args.timesteps is not None:
        run["n_timesteps"] = args.timesteps
    if args.n_envs is not None:
        run["n_envs"] = args.n_envs
    if args.task is not None:
        run["task"] = args.task
    if args.residual is not None:
        run["residual"] = True
    if args.residual_expert is not None:
        run["residual_expert"] = args.residual_expert
    if args.bc_warmstart is not None:
        run["bc_warmstart"] = args.bc_warmstart
    run["env_kwargs"] = {**(run.get("env_kwargs") or {}), **args.env_kwargs}
    ppo = {**block, **args.hyperparams}
    if run["n_timesteps"] < 0 or (run["n_timesteps"] == 0 and run["bc_warmstart"] <= 0):
        raise ValueError(f"timesteps must be positive (0 only with --bc-warmstart: imitation only), "
                         f"got {run['n_timesteps']}")
    if run["n_envs"] < 1:
        raise ValueError(f"n_envs must be at least 1, got {run['n_envs']}")
    if run["bc_warmstart"] < 0:
        raise ValueError(f"bc_warmstart must be non-negative, got {run['bc_warmstart']}")
    return run, ppo
