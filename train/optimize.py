"""Hyperparameter search with Optuna, rl-zoo3 style: ``python -m train --optimize --n-trials N``.

Each trial is one run of ``python -m train``: the config's settings (``--config``, flags) with the
trial's sampled ones (:data:`SEARCH_SPACES`, the one place the sampled space is written), trained into
``LOG/optuna/STUDY/trial_K`` and evaluated in MuJoCo by its EvalCallback on the *tuning* seeds
(``--tuning-seeds``, validation seeds 0–99 by default, apart from the ``run.eval_seeds`` 900–949 that pick
a run's ``best/``), for ``-n`` env steps (the algorithm's timesteps × ``knot_hold`` in "null_knots"
mode, so that trials of every action mode see as many episodes). Every evaluation's median torque ratio
to pinv is reported to the pruner at its env step; the objective, minimized, is the last one
(``train.evaluation``).

Trials share the study through Optuna's storage (default: the SQLite file ``LOG/optuna/STUDY/study.db``),
so that several processes, or machines with one database server, work on one study: ``--n-jobs K``
starts K worker processes here, and another ``python -m train --optimize --storage URL --study-name NAME``
elsewhere attaches to the same study. The sampler is TPE (seeded by ``--sampler-seed``; with parallel
workers the order in which trials finish, and so the suggestions, can differ), the pruner Optuna's
median or successive-halving pruner.

After the trials this process writes ``LOG/optuna/STUDY/best.yml``: the config with the best trial's
settings, one block per env id as in ``train/configs/``, for ``python -m train --config``; and
``trials.csv``, every trial's settings, state and value.
"""

from __future__ import annotations

import argparse
import math
import os
from typing import Any, Callable

import yaml
from stable_baselines3.common.callbacks import BaseCallback

from envs.settings import PATH_AXES, EnvSettings
from envs.seeds import parse_seeds
from train.config import RunConfig



# ------------------------------------------------------------------------- the sampled space
def _net(width: int) -> dict[str, list[int]]:
    return {"pi": [width, width], "vf": [width, width]}


def sample_action(trial: Any, base: RunConfig) -> tuple[dict[str, Any], int]:
    """The action mode (the null speed itself, its rate, or knots held for 5 or 10 env steps) and its
    scale; (settings, env steps per agent action). A config in a ``path`` mode keeps its mode (the env's
    ``action_mode`` is the agent's): the study tunes the rest."""
    if base.action.mode in PATH_AXES:
        return {}, 1
    mode = trial.suggest_categorical("action_mode", ["null_speed", "null_accel", "null_knots"])
    settings: dict[str, Any] = {"action.mode": mode}
    hold = 1
    if mode == "null_accel":
        settings["action.null_accel_step"] = trial.suggest_float("null_accel_step", 0.02, 0.3, log=True)
    if mode == "null_knots":
        hold = settings["action.knot_hold"] = trial.suggest_categorical("knot_hold", [5, 10])
    return settings, hold


def sample_reward(trial: Any) -> dict[str, Any]:
    """The reward's shape: the episode's torque relative to pinv's (−10 × the ratio), or the env's own
    (−∫Σ|τᵢ|dt in N·m·s) with VecNormalize scaling the returns."""
    if trial.suggest_categorical("reward", ["relative", "own"]) == "relative":
        return {"reward.relative": 10.0, "env.normalize": {"norm_obs": True, "norm_reward": False, "clip_obs": 10.0}}
    return {"reward.relative": 0.0, "env.normalize": {"norm_obs": True, "norm_reward": True, "clip_obs": 10.0,
                                                      "gamma": 0.99}}


#: Observations the twin cannot give as MuJoCo does (joint rates 8–10 and 26, the hand error 12–13), and the
#: agent's own past (null speed 28–29, previous action 30; in the ``path`` modes the previous path action 33–34).
TWIN_DIFFERS = [8, 9, 10, 12, 13, 26]
OWN_PAST = [28, 29, 30]
PATH_OWN_PAST = [33, 34]


def sample_observation(trial: Any, base: RunConfig) -> dict[str, Any]:
    """What the agent sees: the env's observation without :data:`TWIN_DIFFERS`, with or without its own past,
    plus the task (``task_features``)."""
    own = trial.suggest_categorical("observe_own_past", [False, True])
    past = OWN_PAST + (PATH_OWN_PAST if base.action.mode in PATH_AXES else [])
    return {"action.drop_observations": TWIN_DIFFERS + ([] if own else past), "action.task_features": True}


def sample_ppo(trial: Any, base: RunConfig) -> dict[str, Any]:
    """PPO's sampled settings, as ``section.field`` names (or the algorithm's keyword arguments)."""
    settings, hold = sample_action(trial, base)
    episode = EnvSettings.from_kwargs(base.env.kwargs).n_steps  # env steps per episode
    n_envs = base.env.n_envs * trial.suggest_categorical("n_envs_factor", [1, 4])  # samples per update
    n_steps = max(1, trial.suggest_categorical("rollout_episodes", [1, 2]) * episode // hold)
    batch = max(2, n_steps * n_envs // trial.suggest_categorical("n_minibatches", [1, 4, 16]))
    width = trial.suggest_categorical("net_width", [64, 128])
    return {
        **settings, **sample_reward(trial), **sample_observation(trial, base), "env.n_envs": n_envs,
        "algo.n_steps": n_steps, "algo.batch_size": batch,
        "algo.learning_rate": trial.suggest_float("learning_rate", 1e-5, 1e-3, log=True),
        "algo.n_epochs": trial.suggest_categorical("n_epochs", [1, 3, 5, 10]),
        "algo.gamma": trial.suggest_categorical("gamma", [0.98, 0.99, 0.995, 1.0]),
        "algo.gae_lambda": trial.suggest_categorical("gae_lambda", [0.9, 0.95, 0.98, 1.0]),
        "algo.clip_range": trial.suggest_categorical("clip_range", [0.1, 0.2, 0.3]),
        "algo.target_kl": trial.suggest_categorical("target_kl", [None, 0.01, 0.05]),
        "algo.use_sde": trial.suggest_categorical("use_sde", [False, True]),
        "algo.policy_kwargs": {"net_arch": _net(width),
                               "log_std_init": trial.suggest_float("log_std_init", -5.0, -1.0)},
    }


def sample_sac(trial: Any, base: RunConfig) -> dict[str, Any]:
    """SAC's sampled settings (see :func:`sample_ppo`); one collection is one step of every env."""
    settings, _ = sample_action(trial, base)
    width = trial.suggest_categorical("net_width", [64, 128])  # 256 × 256: 5–10× slower updates on one core
    return {
        **settings, **sample_reward(trial), **sample_observation(trial, base),
        "algo.learning_rate": trial.suggest_float("learning_rate", 3e-5, 1e-3, log=True),
        "algo.batch_size": trial.suggest_categorical("batch_size", [256, 1024]),
        "algo.gradient_steps": trial.suggest_categorical("gradient_steps", [1, 2, 4]),
        "algo.gamma": trial.suggest_categorical("gamma", [0.98, 0.99, 0.995]),
        "algo.tau": trial.suggest_categorical("tau", [0.005, 0.02]),
        "algo.target_entropy": trial.suggest_categorical("target_entropy", [-1.0, -3.0, -6.0]),
        "algo.use_sde": trial.suggest_categorical("use_sde", [False, True]),
        "algo.policy_kwargs": {"net_arch": [width, width],
                               "log_std_init": trial.suggest_float("log_std_init", -5.0, -1.0)},
    }


#: The sampled space of each algorithm: (trial, the base config) → settings (the one place it is written).
SEARCH_SPACES: dict[str, Callable[[Any, RunConfig], dict[str, Any]]] = {"ppo": sample_ppo, "sac": sample_sac}


# ------------------------------------------------------------------------- one trial
class ReportToTrial(BaseCallback):
    """After each evaluation (``callback_after_eval``): report the median ratio to the trial, stop if pruned."""

    def __init__(self, trial: Any) -> None:
        super().__init__()
        self.trial = trial
        self.last = math.nan
        self.pruned = False

    def _on_step(self) -> bool:
        evaluation = self.parent
        self.last = evaluation.last_median_ratio
        if evaluation.num_timesteps == 0:  # the starting agent: nothing trained yet, nothing to prune
            return True
        self.trial.report(self.last, evaluation.env_steps)  # env steps: trials of every action mode compare
        self.pruned = self.trial.should_prune()
        return not self.pruned


def trial_config(base: RunConfig, settings: dict[str, Any], tuning_seeds: list[int], n_evaluations: int
                 ) -> RunConfig:
    """The trial's run settings: ``base`` with ``settings``, for ``base.algo.n_timesteps`` env steps (the
    algorithm's timesteps × ``knot_hold`` in "null_knots" mode), evaluated ``n_evaluations`` times on the
    tuning seeds."""
    hold = base.replace(**settings).action_spec().hold
    steps = max(base.algo.n_timesteps // hold, 1)
    return base.replace(**settings, **{"algo.n_timesteps": steps, "run.eval_seeds": tuning_seeds,
                                       "run.eval_freq": max(steps // n_evaluations, 1), "run.save_freq": 0,
                                       "run.best_metric": "median_ratio", "run.verbose": 0})


def objective(trial: Any, base: RunConfig, root: str, tuning_seeds: list[int], n_evaluations: int) -> float:
    """Train one trial into ``root/trial_K``; the last evaluation's median torque ratio to pinv."""
    import optuna

    from train.trainer import train

    settings = SEARCH_SPACES[base.algo.name](trial, base)
    trial.set_user_attr("settings", settings)
    cfg = trial_config(base, settings, tuning_seeds, n_evaluations)
    report = ReportToTrial(trial)
    result = train(cfg, os.path.join(root, f"trial_{trial.number}"), progress_bar=False, after_eval=report)
    if result.interrupted and not report.pruned:
        raise KeyboardInterrupt
    if report.pruned:
        raise optuna.TrialPruned()
    return report.last


# ------------------------------------------------------------------------- the study
def make_sampler(name: str, seed: int, n_startup_trials: int) -> Any:
    import optuna

    if name == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    return optuna.samplers.TPESampler(n_startup_trials=n_startup_trials, seed=seed, multivariate=True)


def make_pruner(name: str, n_startup_trials: int, first_report: int) -> Any:
    """Optuna's median pruner (from the second report on, the first being ``first_report`` env steps in), its
    successive halving, or none."""
    import optuna

    if name == "median":
        return optuna.pruners.MedianPruner(n_startup_trials=n_startup_trials, n_warmup_steps=int(1.5 * first_report))
    if name == "halving":
        return optuna.pruners.SuccessiveHalvingPruner()
    return optuna.pruners.NopPruner()


def study_paths(log_folder: str, study_name: str, storage: str | None) -> tuple[str, str]:
    """(the study's folder, its storage URL: ``storage`` or the folder's SQLite file)."""
    root = os.path.join(log_folder, "optuna", study_name)
    return root, storage or f"sqlite:///{os.path.abspath(os.path.join(root, 'study.db'))}"


def run_worker(block: dict[str, Any], env_id: str, storage: str, study_name: str, root: str, n_trials: int,
               tuning_seeds: list[int], n_evaluations: int, sampler: str, sampler_seed: int, pruner: str,
               n_startup_trials: int) -> None:
    """One worker process: ``n_trials`` trials of the study in ``storage`` (created if missing)."""
    import optuna

    from envs.cli import single_threaded

    single_threaded()
    base = RunConfig.from_block(block, env_id)
    study = optuna.create_study(storage=storage, study_name=study_name, direction="minimize", load_if_exists=True,
                                sampler=make_sampler(sampler, sampler_seed, n_startup_trials),
                                pruner=make_pruner(pruner, n_startup_trials, base.algo.n_timesteps // n_evaluations))
    # a trial whose agent breaks the env (NaN actions) or the algorithm fails; the study goes on
    study.optimize(lambda trial: objective(trial, base, root, tuning_seeds, n_evaluations), n_trials=n_trials,
                   gc_after_trial=True, catch=(ValueError, RuntimeError, FloatingPointError))


def optimize(base: RunConfig, args: argparse.Namespace) -> str:
    """Run ``args.n_trials`` trials over ``args.n_jobs`` processes; write ``best.yml`` and ``trials.csv``.

    Returns:
        the path of ``best.yml`` (empty if no trial completed).
    """
    import multiprocessing

    import optuna

    study_name = args.study_name or f"{base.algo.name}_{base.env.id}"
    root, storage = study_paths(args.log_folder or "logs", study_name, args.storage)
    os.makedirs(root, exist_ok=True)
    tuning_seeds = parse_seeds(args.tuning_seeds)
    shares = [args.n_trials // args.n_jobs + (k < args.n_trials % args.n_jobs) for k in range(args.n_jobs)]
    work = dict(block=base.to_block(), env_id=base.env.id, storage=storage, study_name=study_name, root=root,
                tuning_seeds=tuning_seeds, n_evaluations=args.n_evaluations, sampler=args.sampler,
                pruner=args.pruner, n_startup_trials=args.n_startup_trials)
    work["block"]["env"]["id"] = base.env.id
    # create the study here first, so that the workers do not race to create its tables
    optuna.create_study(storage=storage, study_name=study_name, direction="minimize", load_if_exists=True)
    context = multiprocessing.get_context("spawn")
    workers = [context.Process(target=run_worker, kwargs={**work, "n_trials": share, "sampler_seed":
                                                          args.sampler_seed + k})
               for k, share in enumerate(shares[1:], start=1) if share > 0]
    for worker in workers:
        worker.start()
    try:
        run_worker(**work, n_trials=shares[0], sampler_seed=args.sampler_seed)
    finally:
        for worker in workers:
            worker.join()
    study = optuna.load_study(study_name=study_name, storage=storage)
    write_trials(study, os.path.join(root, "trials.csv"))
    return write_best(study, base, root, storage)


def write_trials(study: Any, path: str) -> None:
    """Every trial of ``study`` as one CSV row: number, state, value, last reported step, seconds, parameters."""
    import csv

    names = sorted({name for t in study.trials for name in t.params})
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["number", "state", "value", "last_step", "seconds", *names])
        for t in study.trials:
            seconds = (t.datetime_complete - t.datetime_start).total_seconds() if t.datetime_complete else ""
            writer.writerow([t.number, t.state.name, "" if t.value is None else t.value,
                             max(t.intermediate_values, default=""), seconds, *(t.params.get(n, "") for n in names)])


def write_best(study: Any, base: RunConfig, root: str, storage: str) -> str:
    """``root/best.yml``: ``base`` with the best completed trial's settings (its eval seeds kept)."""
    import optuna

    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE and math.isfinite(t.value)]
    if not done:
        print(f"no trial of study {study.study_name!r} has completed yet", flush=True)
        return ""
    best = min(done, key=lambda t: t.value)
    settings = best.user_attrs["settings"]
    hold = base.replace(**settings).action_spec().hold
    cfg = base.replace(**settings, **{"algo.n_timesteps": max(base.algo.n_timesteps // hold, 1)})
    path = os.path.join(root, "best.yml")
    with open(path, "w") as f:
        f.write(f"# The best trial of Optuna study {study.study_name!r} ({storage}): trial {best.number}, median\n"
                f"# torque ratio to pinv {best.value:.4f} on its tuning seeds after {base.algo.n_timesteps} env steps.\n"
                f"# python -m train --config {path}\n")
        yaml.safe_dump({base.env.id: cfg.to_block()}, f, sort_keys=False)
    print(f"best trial {best.number}: median ratio to pinv {best.value:.4f}; settings in {path}", flush=True)
    return path
