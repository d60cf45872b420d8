"""What a run's ``EvalCallback`` measures, in MuJoCo on validation seeds: the scoreboard's metric.

:class:`TorqueEvalCallback` is SB3's ``EvalCallback`` (deterministic episodes on ``run.eval_seeds``,
``evaluations.npz``, the mean return) plus the number every table of this project reports: the
median over tasks of the agent's episode torque ∫Σ|τᵢ|dt over pinv's on the same task, measured in
MuJoCo, under ``envs.metrics``' ``"worst"`` rule: a task the agent fails counts as an infinite ratio
(so a median above 1 can mean that half the tasks failed); a task pinv fails is left out.
``evaluations.npz`` gains, per evaluation:

* ``task_seeds`` [S] and ``pinv_torques`` [S] N·m·s: the eval seeds (sorted) and pinv's torque on each;
* ``torques`` [E×S] N·m·s and ``task_success`` [E×S] bool: the agent's episode on each seed;
* ``median_ratio`` [E]: the median ratio to pinv; ``wall_seconds`` [E]: the run's wall time so far
  (over ``--resume`` invocations too); ``env_steps`` [E]: the env steps trained (0.1 s each: the
  algorithm's timesteps × the env steps one agent action holds, 10 in "null_knots" mode).

With ``run.best_metric: median_ratio`` the run's ``best/`` is the agent with the lowest median ratio
(ties: the earlier); with ``reward`` (the default) SB3's highest mean return.

Two returns appear in a run's log, on different tasks and envs: ``rollout/ep_rew_mean`` is the training
episodes' (the training envs, training tasks, stochastic actions), ``eval/mean_reward`` and the ``Eval``
lines are MuJoCo's on the validation tasks (deterministic actions). Both are returns of the training
reward before VecNormalize's scaling; :func:`returns_legend` says so in the log, once per run.
"""

from __future__ import annotations

import os
import time
from typing import Any, Callable

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import EvalCallback

from envs import metrics
from policies import PseudoInverse
from policies.base import rollout
from train.config import BEST_METRICS, RunConfig

#: The arrays :class:`TorqueEvalCallback` adds to ``evaluations.npz`` (per evaluation unless noted).
RATIO_KEYS = ("torques", "task_success", "median_ratio", "wall_seconds", "env_steps")


def pinv_torques(make_env: Callable[[], gym.Env], seeds: list[int]) -> np.ndarray:
    """pinv's MuJoCo episode torque [N·m·s] on each random task of ``seeds`` → [len(seeds)] (NaN where it fails)."""
    env, policy = make_env(), PseudoInverse()
    out = np.full(len(seeds), np.nan)
    try:
        for k, seed in enumerate(seeds):
            env.reset(seed=int(seed))
            task = env.unwrapped.task
            info = rollout(env, policy, {"q0": task.q0, "target": task.target})
            if info.get("success"):
                out[k] = float(info["episode_torque"])
    finally:
        env.close()
    return out


def median_ratio(torques: np.ndarray, success: np.ndarray, pinv: np.ndarray) -> float:
    """Median over tasks of torque / pinv's torque, [S] arrays (``pinv`` NaN where pinv fails); NaN if pinv
    solves no task."""
    # A failed task counts as +inf so that a checkpoint cannot win by failing its hardest tasks.
    ratios = metrics.paired_ratios(np.where(success, torques, np.nan), pinv, failed="worst")
    value = metrics.median(ratios)
    return float("nan") if value is None else value


class EvalFromStart(EvalCallback):
    """``EvalCallback`` that also evaluates the agent a new run starts from, so that ``best/``
    is never worse than what the stages before the algorithm made (a resumed run keeps its own ``best/``)."""

    def _on_training_start(self) -> None:
        super()._on_training_start()
        if self.eval_freq > 0 and self.n_calls == 0 and self.model.num_timesteps == 0:
            self._on_step()  # n_calls % eval_freq == 0: one evaluation now


class TorqueEvalCallback(EvalFromStart):
    """:class:`EvalFromStart` that measures the median torque ratio to pinv (see the module docstring).

    The eval env must reset through ``seeds`` (``train.environments.FixedSeedCycle``, which puts
    ``task_seed`` in every step's info) and record episodes as SB3's ``Monitor`` with the
    ``episode_torque`` and ``success`` keys.

    Args:
        eval_env: the MuJoCo eval env (one env).
        seeds: its validation seeds.
        pinv: pinv's torque on each seed [len(seeds)] (:func:`pinv_torques`).
        best_metric: one of :data:`BEST_METRICS`.
        save_best: saves the model it is given to ``best/`` (called on a new best median ratio, with
            ``median_ratio``).
        wall_offset: wall seconds of earlier invocations of this run (``--resume``).
        started: when this invocation started (``time.time()``; default now), so stages before the
            algorithm count in ``wall_seconds``.
        hold: env steps per algorithm timestep (``ActionSpec.hold``).
        **kwargs: ``EvalCallback``'s (with ``best_metric`` "median_ratio", ``callback_on_new_best`` is not used);
            ``verbose`` ≥ 1 prints one labelled line per evaluation (in place of ``EvalCallback``'s).
    """

    def __init__(self, eval_env: Any, seeds: list[int], pinv: np.ndarray, best_metric: str = "reward",
                 save_best: Callable[[Any], None] | None = None, wall_offset: float = 0.0, started: float | None = None,
                 hold: int = 1, **kwargs: Any) -> None:
        if best_metric not in BEST_METRICS:
            raise ValueError(f"best_metric must be one of {', '.join(BEST_METRICS)}, got {best_metric!r}")
        if best_metric == "median_ratio":
            kwargs["callback_on_new_best"] = None
        self.report = int(kwargs.pop("verbose", 0))
        super().__init__(eval_env, n_eval_episodes=len(seeds), verbose=0, **kwargs)
        order = np.argsort(seeds)
        self.seeds = np.asarray(seeds, dtype=int)[order]
        self.pinv = np.asarray(pinv, dtype=float)[order]
        self._index = {int(s): k for k, s in enumerate(self.seeds)}
        self.best_metric = best_metric
        self.save_best = save_best
        self.wall_offset = float(wall_offset)
        self.hold = int(hold)
        self._started = time.time() if started is None else float(started)
        self._episodes: dict[int, tuple[float, bool]] = {}
        self.evaluations_torques: list[np.ndarray] = []
        self.evaluations_task_success: list[np.ndarray] = []
        self.evaluations_median_ratio: list[float] = []
        self.evaluations_wall_seconds: list[float] = []
        self.evaluations_env_steps: list[int] = []
        self.best_median_ratio = float("inf")

    # ------------------------------------------------------------------ one evaluation
    def _log_success_callback(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
        super()._log_success_callback(locals_, globals_)
        info = locals_["info"]
        if locals_["done"] and "episode" in info:
            episode = info["episode"]
            self._episodes[int(info["task_seed"])] = (float(episode["episode_torque"]), bool(episode["success"]))

    @property
    def last_torques(self) -> tuple[np.ndarray, np.ndarray]:
        """The latest evaluation's torque [S] N·m·s and success [S] per seed (NaN, False for a seed not run)."""
        torques, success = np.full(len(self.seeds), np.nan), np.zeros(len(self.seeds), dtype=bool)
        for seed, (torque, ok) in self._episodes.items():
            torques[self._index[seed]], success[self._index[seed]] = torque, ok
        return torques, success

    @property
    def env_steps(self) -> int:
        """Env steps trained so far (timesteps × :attr:`hold`)."""
        return int(self.num_timesteps) * self.hold

    @property
    def last_median_ratio(self) -> float:
        """The latest evaluation's median torque ratio to pinv (``callback_after_eval`` may read it)."""
        return median_ratio(*self.last_torques, self.pinv)

    def _on_step(self) -> bool:
        due = self.eval_freq > 0 and self.n_calls % self.eval_freq == 0
        if due:
            self._episodes = {}
        best = self.best_mean_reward
        continue_training = super()._on_step()
        if due:
            self._record()
            if self.best_metric == "reward" and self.best_mean_reward > best and self.report >= 1:
                print("New best mean return!", flush=True)
        return continue_training

    def _record(self) -> None:
        """Append the latest evaluation's torques and ratio, rewrite ``evaluations.npz``, save a new best."""
        torques, success = self.last_torques
        ratio = median_ratio(torques, success, self.pinv)
        self.evaluations_torques.append(torques)
        self.evaluations_task_success.append(success)
        self.evaluations_median_ratio.append(ratio)
        self.evaluations_wall_seconds.append(self.wall_offset + time.time() - self._started)
        self.evaluations_env_steps.append(self.env_steps)
        self.logger.record("eval/median_ratio_to_pinv", ratio)
        self.logger.record("eval/success_rate_tasks", float(success.mean()))
        if self.report >= 1:
            returns = np.asarray(self.evaluations_results[-1] if self.evaluations_results
                                 else [self.last_mean_reward])
            print(f"Eval num_timesteps={self.num_timesteps} (MuJoCo, {len(self.seeds)} validation tasks, "
                  f"deterministic): return {returns.mean():.2f} ± {returns.std():.2f} (training reward, "
                  f"unnormalized), median torque ratio to pinv {ratio:.4f} ({int(success.sum())}/{len(success)} "
                  f"solved)", flush=True)
        if self.log_path is not None:  # EvalCallback's log, "evaluations" (np.savez adds .npz)
            path = self.log_path if self.log_path.endswith(".npz") else self.log_path + ".npz"
            with np.load(path) as log:
                arrays = {key: log[key] for key in log.files if key not in RATIO_KEYS + ("task_seeds", "pinv_torques")}
            np.savez(path, **arrays, task_seeds=self.seeds, pinv_torques=self.pinv,
                     torques=np.array(self.evaluations_torques), task_success=np.array(self.evaluations_task_success),
                     median_ratio=np.array(self.evaluations_median_ratio),
                     wall_seconds=np.array(self.evaluations_wall_seconds),
                     env_steps=np.array(self.evaluations_env_steps, dtype=np.int64))
        if self.best_metric == "median_ratio" and ratio < self.best_median_ratio:
            self.best_median_ratio = ratio
            if self.report >= 1:
                print("New best median torque ratio!", flush=True)
            if self.save_best is not None:
                self.save_best(self.model)

    # ------------------------------------------------------------------ resume
    def continue_from(self, log: dict[str, np.ndarray], keep: np.ndarray) -> None:
        """Carry an earlier invocation's ratio log (``evaluations.npz`` arrays; ``keep`` the evaluations up to
        the resumed step) into this one."""
        if "median_ratio" not in log or not np.array_equal(log["task_seeds"], self.seeds):
            return
        self.evaluations_torques = list(log["torques"][keep])
        self.evaluations_task_success = list(log["task_success"][keep])
        self.evaluations_median_ratio = log["median_ratio"][keep].tolist()
        self.evaluations_wall_seconds = log["wall_seconds"][keep].tolist()
        env_steps = log["env_steps"] if "env_steps" in log else log["timesteps"] * self.hold  # a log without them
        self.evaluations_env_steps = env_steps[keep].tolist()
        if self.evaluations_median_ratio:
            self.best_median_ratio = float(np.min(self.evaluations_median_ratio))


def wall_seconds_so_far(folder: str) -> float:
    """Wall time of a run folder's earlier invocations [s] (``metadata.json``), for ``--resume``."""
    import json

    path = os.path.join(folder, "metadata.json")
    if not os.path.isfile(path):
        return 0.0
    with open(path) as f:
        meta = json.load(f)
    return float(meta.get("wall_seconds", 0.0)) + sum(float(h.get("wall_seconds", 0.0))
                                                      for h in meta.get("history", []))


def returns_legend(cfg: RunConfig) -> str:
    """One line naming what the two returns in a run's log are (see the module docstring)."""
    envs = ("the twin vector env" if cfg.env.vec_env == "twin" else "MuJoCo") + f" ×{cfg.env.n_envs}"
    relative = cfg.reward.relative
    torque = f"−{relative:g} × torque / pinv's" if relative else "the env's −torque_weight·∫Σ|τᵢ|dt"
    seeds = cfg.run.eval_seeds
    return (f"returns: rollout/ep_rew_mean = training episodes ({envs}, training tasks from seed "
            f"{cfg.training_seed_start}, stochastic actions); "
            f"eval/mean_reward = MuJoCo episodes on validation tasks {min(seeds)}–{max(seeds)} (deterministic "
            f"actions); both unnormalized returns of the training reward ({torque}, tracking and failure terms)")
