"""The command line of ``python -m train``: its flags, their checks, and the run settings they resolve to.

Flags left out keep the config's value (or, with ``--resume``, the run's own). Every check here runs
before torch, SB3 or MuJoCo load, so that bad input is refused in one line (exit status 2).
"""

from __future__ import annotations

import argparse
import glob
import importlib.util
import os
import re

from envs.cli import KeyValueAction, OneLineParser
from envs.seeds import VALIDATION_SEEDS, parse_seeds
from train.algorithms import ALGOS
from train.config import CONFIG_FILE, DEFAULT_CONFIG, DEFAULT_ENV, RunConfig, nested

DEFAULT_LOG_FOLDER = "logs"
#: ``--optimize``'s samplers and pruners (``train.optimize``).
SAMPLERS = ("tpe", "random")
PRUNERS = ("median", "halving", "none")
#: The optional dependency ``--optimize`` needs, and the extra of the package that installs it.
OPTIMIZE_EXTRA = ("optuna", 'pip install -e ".[optimize]"')


def build_parser() -> argparse.ArgumentParser:
    """Flags left out keep the config's value (or, with ``--resume``, the run's own)."""
    p = OneLineParser(prog="python -m train", description="Train an agent (SB3 PPO or SAC) on SpaceManipulator-v0 "
                                                          "to cut joint torque.")
    p.add_argument("--algo", default=None, choices=ALGOS, help="RL algorithm (config: algo.name)")
    p.add_argument("--env", default=None, help=f"environment id (default {DEFAULT_ENV})")
    p.add_argument("-n", "--timesteps", type=int, default=None,
                   help="env steps to train in this run (config: algo.n_timesteps)")
    p.add_argument("--seed", type=int, default=None,
                   help="random seed (config: run.seed; not an evaluation seed 1000-9999)")
    p.add_argument("--n-envs", type=int, default=None, help="parallel envs (config: env.n_envs)")
    p.add_argument("--task", choices=["reference", "random"], default=None, help="training task (config: env.task)")
    p.add_argument("--env-kwargs", nargs="+", action=KeyValueAction, default=None, metavar="K:V",
                   help="env settings (envs.settings.EnvSettings; config: env.kwargs)")
    p.add_argument("--hyperparams", "-params", nargs="+", action=KeyValueAction, default=None, metavar="K:V",
                   help="override settings: section.field (e.g. clone.epochs:2) or the algorithm's own arguments "
                        "(e.g. learning_rate:1e-4)")
    p.add_argument("--config", default=None, help="YAML of settings (default: train/configs/ppo.yml; "
                                                  "train/configs/smoke.yml runs every stage in seconds)")
    p.add_argument("-f", "--log-folder", default=None, help=f"where run folders go (default: {DEFAULT_LOG_FOLDER})")
    p.add_argument("-tb", "--tensorboard", default=None, help="tensorboard log folder (default: RUN/tb)")
    p.add_argument("--eval-freq", type=int, default=None, help="evaluate every N total env steps (≤ 0: never)")
    p.add_argument("--save-freq", type=int, default=None, help="checkpoint every N total env steps (≤ 0: never)")
    p.add_argument("--resume", default=None, metavar="RUN",
                   help="continue a run (its folder, model.zip or a checkpoint) with its own settings, in its folder")
    p.add_argument("--residual", action="store_true", default=None,
                   help="learn a residual on top of the expert (config: action.residual)")
    p.add_argument("--residual-expert", default=None, help="expert for --residual (config: action.expert)")
    p.add_argument("--bc-warmstart", type=int, default=None, metavar="N",
                   help="imitate the expert for N samples before the algorithm (config: expert.samples)")
    p.add_argument("--name", default=None, help="run folder name (default: ENV_N)")
    p.add_argument("--device", default="cpu", help="torch device")
    p.add_argument("--no-progress-bar", action="store_true", help="disable the progress bar")
    p.add_argument("-v", "--verbose", type=int, default=None, help="SB3 verbosity (config: run.verbose, default 1)")
    tune = p.add_argument_group("hyperparameter search (train.optimize; -n is each trial's budget in env steps)")
    tune.add_argument("--optimize", "-optimize", "--optimize-hyperparameters", action="store_true",
                      help="search the config's settings with Optuna instead of training one run")
    tune.add_argument("--n-trials", type=int, default=None, help="trials this invocation adds (default 10)")
    tune.add_argument("--n-jobs", type=int, default=None, help="worker processes sharing the study (default 1)")
    tune.add_argument("--storage", default=None, metavar="URL",
                      help="Optuna storage shared by the workers (default: sqlite:///LOG/optuna/STUDY/study.db)")
    tune.add_argument("--study-name", default=None, help="study name (default: ALGO_ENV)")
    tune.add_argument("--sampler", choices=SAMPLERS, default=None, help="Optuna sampler (default tpe)")
    tune.add_argument("--sampler-seed", type=int, default=None, help="the sampler's seed (default 0; worker k: +k)")
    tune.add_argument("--pruner", choices=PRUNERS, default=None,
                      help="Optuna pruner (default median)")
    tune.add_argument("--n-startup-trials", type=int, default=None,
                      help="trials before TPE and the median pruner act (default 5)")
    tune.add_argument("--n-evaluations", type=int, default=None,
                      help="evaluations per trial, each reported to the pruner (default 4)")
    tune.add_argument("--tuning-seeds", default=None, metavar="LIST",
                      help="validation seeds of the trials' evaluations (default 0-99)")
    return p


#: ``--optimize``'s flags and their defaults (given without ``--optimize``, they are refused); the tuning seeds
#: are validation seeds apart from the ``run.eval_seeds`` (900–949) that pick a shipped run's ``best/``.
OPTIMIZE_DEFAULTS = {"n_trials": 10, "n_jobs": 1, "storage": None, "study_name": None, "sampler": "tpe",
                     "sampler_seed": 0, "pruner": "median", "n_startup_trials": 5, "n_evaluations": 4,
                     "tuning_seeds": "0-99"}


def check_optimize_flags(args: argparse.Namespace) -> None:
    """Fill in ``--optimize``'s defaults and check them; ValueError (one line) for a bad or misplaced flag."""
    given = [_flag(dest) for dest in OPTIMIZE_DEFAULTS if getattr(args, dest) is not None]
    if not args.optimize:
        if given:
            raise ValueError(f"{', '.join(given)} only apply with --optimize")
        return
    module, install = OPTIMIZE_EXTRA
    if importlib.util.find_spec(module) is None:
        raise ValueError(f"--optimize needs {module}, which is not installed: {install}")
    if args.resume:
        raise ValueError("--optimize starts new trials; it cannot --resume a run")
    if args.name:
        raise ValueError("--optimize names its trials' folders itself (LOG/optuna/STUDY/trial_K); use --study-name")
    for dest, default in OPTIMIZE_DEFAULTS.items():
        if getattr(args, dest) is None:
            setattr(args, dest, default)
    for dest in ("n_trials", "n_jobs", "n_evaluations"):
        if getattr(args, dest) < 1:
            raise ValueError(f"{_flag(dest)} must be at least 1, got {getattr(args, dest)}")
    if args.n_startup_trials < 0:
        raise ValueError(f"--n-startup-trials must be non-negative, got {args.n_startup_trials}")
    if args.storage is not None and "://" not in args.storage:
        raise ValueError(f"--storage must be a database URL such as sqlite:///study.db, got {args.storage!r}")
    seeds = parse_seeds(args.tuning_seeds)
    if not seeds or any(s not in VALIDATION_SEEDS for s in seeds):
        raise ValueError(f"--tuning-seeds must be validation seeds ({VALIDATION_SEEDS.start}–"
                         f"{VALIDATION_SEEDS.stop - 1}), got {args.tuning_seeds!r}")
    if args.study_name is not None and (not args.study_name or os.sep in args.study_name):
        raise ValueError(f"--study-name must be a plain name (it names a folder), got {args.study_name!r}")


#: Flags that change what is trained; ``--resume`` refuses them (the run's config.yml decides).
RESUME_REFUSED = ("config", "env", "task", "env_kwargs", "hyperparams", "residual", "residual_expert",
                  "bc_warmstart", "name", "log_folder", "algo")
#: Flags that ``--resume`` applies on top of the run's settings: flag dest → setting.
OVERRIDES = {"timesteps": "algo.n_timesteps", "n_envs": "env.n_envs", "seed": "run.seed",
             "eval_freq": "run.eval_freq", "save_freq": "run.save_freq", "verbose": "run.verbose"}


def _flag(dest: str) -> str:
    return {"log_folder": "-f/--log-folder", "hyperparams": "--hyperparams"}.get(dest, "--" + dest.replace("_", "-"))


def resolve(args: argparse.Namespace, run_folder: str | None = None) -> RunConfig:
    """The run's settings: the config file (or, resuming, ``run_folder``'s) plus the flags given.

    Raises:
        FileNotFoundError, ValueError: for a missing file, a bad key or value, or a flag that
            ``--resume`` cannot honour.
    """
    overrides = {setting: getattr(args, dest) for dest, setting in OVERRIDES.items() if getattr(args, dest) is not None}
    if run_folder is not None:
        given = [_flag(dest) for dest in RESUME_REFUSED if getattr(args, dest) is not None]
        if given:
            raise ValueError(f"--resume continues the run with its own {CONFIG_FILE} and folder; "
                             f"{', '.join(given)} cannot change it (start a new run instead)")
        return RunConfig.from_run_folder(run_folder).replace(**overrides)
    env = args.env or DEFAULT_ENV
    base = RunConfig.from_file(args.config or DEFAULT_CONFIG, env, check_algo=False)  # checked once, below
    if args.task is not None:
        overrides["env.task"] = args.task
    if args.algo is not None:
        overrides["algo.name"] = args.algo
    if args.residual:
        overrides["action.residual"] = True
    if args.residual_expert is not None:
        overrides["action.expert"] = args.residual_expert
    if args.bc_warmstart is not None:
        overrides["expert.samples"] = args.bc_warmstart
    if args.env_kwargs:
        overrides["env.kwargs"] = {**base.env.kwargs, **args.env_kwargs}
    block = {**base.to_block(), **overrides}
    if args.hyperparams:
        # unknown keys, named as given (a bare name is checked against the run's algorithm, the config's or --algo's)
        nested({"algo.name": overrides.get("algo.name", base.algo.name), **args.hyperparams}, "--hyperparams")
        block.update(args.hyperparams)
    return RunConfig.from_block(block, env)


# ------------------------------------------------------------------------------- run folders
def next_run_folder(log_folder: str, algo: str, env_id: str) -> str:
    """``LOG_FOLDER/ALGO/ENV_N`` with N one more than the largest existing (rl-zoo3's layout)."""
    root = os.path.join(log_folder, algo)
    existing = [int(m.group(1)) for p in glob.glob(os.path.join(root, f"{env_id}_*"))
                if (m := re.search(r"_(\d+)$", p))]
    return os.path.join(root, f"{env_id}_{max(existing, default=0) + 1}")


def find_run_folder(path: str) -> str:
    """The run folder of ``path``: a run folder, or a model, ``best/`` or checkpoint inside one.

    Raises:
        FileNotFoundError: if ``path`` is missing or no folder above it holds a ``config.yml``.
    """
    path = os.path.abspath(os.path.expanduser(path))
    if not os.path.exists(path):
        raise FileNotFoundError(f"--resume path not found: {path}")
    folder = path if os.path.isdir(path) else os.path.dirname(path)
    for candidate in (folder, os.path.dirname(folder), os.path.dirname(os.path.dirname(folder))):
        if os.path.isfile(os.path.join(candidate, CONFIG_FILE)):
            return candidate
    raise FileNotFoundError(f"--resume: no {CONFIG_FILE} in or above {path}; resume needs a run folder "
                            f"written by python -m train")
