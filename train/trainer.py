"""Train one agent (SB3 PPO or SAC), top to bottom: check → env → model → optional stages → learn → save.

Nothing is written before training starts, so a run that fails on its settings leaves no
run folder. The folder's layout is in :mod:`train.run_folder`. Ctrl-C stops at the next
env step and saves everything (:mod:`train.interrupt`).
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import (
    BaseCallback,
    CallbackList,
    CheckpointCallback,
)
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from policies.twin_rollout import actor_parameters
from train.algorithms import algorithm_class
from train.config import RunConfig
from train.environments import check_env, make_eval_env, make_plain_env, make_train_env
from train.evaluation import TorqueEvalCallback, pinv_torques, returns_legend, wall_seconds_so_far
from train.imitation import behaviour_cloning
from train.interrupt import GracefulInterrupt, StopOnInterrupt, silence
from train.run_folder import (
    SaveAgentCallback,
    continue_evaluations,
    finish_metadata,
    resume_files,
    save_agent,
    start_metadata,
    write_header,
)


@dataclass
class TrainResult:
    """Where a run went and how it ended."""

    folder: str
    num_timesteps: int
    interrupted: bool
    checkpoint: str | None = None  # the Ctrl-C checkpoint, if interrupted


def train(cfg: RunConfig, folder: str, resume: str | None = None, device: str = "cpu",
          tensorboard: str | None = None, progress_bar: bool = True, after_eval: BaseCallback | None = None
          ) -> TrainResult:
    """Train (or, with ``resume``, continue) one agent into ``folder``.

    Args:
        cfg: the run's settings.
        folder: the run folder (a resumed run's own).
        resume: a model to continue from: a run folder, model.zip or checkpoint zip.
        device: torch device.
        tensorboard: tensorboard log folder (default ``folder/tb``).
        progress_bar: show SB3's progress bar.
        after_eval: a callback run after each evaluation (see :func:`make_callbacks`; e.g. an Optuna trial's
            report and pruning).

    Raises:
        FileNotFoundError, ValueError: for bad settings or a bad model to resume,
            before anything is written.
    """
    # 0. settings that only the env can check, in this process (workers would hide the error)
    check_env(cfg)
    if cfg.clone.dataset and not resume:
        from train.stages import check_datasets

        check_datasets(cfg)
    meta = start_metadata(cfg, resume)

    # 1. env
    venv = make_train_env(cfg)
    eval_env = None
    try:
        # 2. model
        model = build_model(cfg, venv, resume, device, tensorboard or os.path.join(folder, "tb"))
        meta["resumed_at_timesteps"] = int(model.num_timesteps) if resume else None

        # 3. optional stages before the algorithm, each adding its metrics to metadata.json (a resumed model
        #    is past them)
        if cfg.expert.samples > 0 and not resume:
            meta.update(behaviour_cloning(model, cfg))
        if cfg.clone.dataset and not resume:
            from train.stages import pretrain  # the training set and the twin only when asked for

            meta.update(pretrain(model, cfg, folder, lambda m, path: save_agent(m, path, cfg),
                                 log=lambda line: print(line, flush=True) if cfg.run.verbose else None))

        # 4. learn
        write_header(folder, cfg)
        callbacks, eval_callback = make_callbacks(cfg, folder, started=meta["start_time"], after_eval=after_eval,
                                                  wall_offset=wall_seconds_so_far(folder) if resume else 0.0)
        if eval_callback is not None:
            eval_env = eval_callback.eval_env
            if resume:
                continue_evaluations(eval_callback, folder, model.num_timesteps)
        if cfg.run.verbose and cfg.algo.n_timesteps > 0:
            print(returns_legend(cfg), flush=True)
        meta["requested_timesteps"] = cfg.algo.n_timesteps
        meta["planned_timesteps"] = rounded_timesteps(model, cfg.algo.n_timesteps) if cfg.algo.n_timesteps > 0 else 0
        interrupted = learn(model, cfg, callbacks, reset_num_timesteps=not resume, progress_bar=progress_bar)

        # 5. save
        checkpoint = None
        if interrupted:
            checkpoint = os.path.join(folder, "checkpoints", f"interrupted_{model.num_timesteps}_steps")
            save_agent(model, checkpoint, cfg)
        save_agent(model, folder, cfg)
        finish_metadata(folder, meta, model, interrupted)
        return TrainResult(folder, int(model.num_timesteps), interrupted, checkpoint)
    finally:
        close_quietly(venv)
        if eval_env is not None:
            close_quietly(eval_env)


def build_model(cfg: RunConfig, venv: VecEnv, resume: str | None, device: str, tensorboard: str
                ) -> BaseAlgorithm:
    """A new agent of ``cfg.algo`` on ``venv`` (VecNormalize'd as configured), or the one to resume with its
    statistics."""
    norm = dict(cfg.env.normalize or {})
    algorithm = algorithm_class(cfg.algo.name)
    verbose = cfg.run.verbose
    if resume:
        model_file, norm_file = resume_files(resume)
        if norm_file is not None:
            venv = VecNormalize.load(norm_file, venv)
            venv.training = True
        elif norm:
            venv = VecNormalize(venv, **norm)
        try:
            model = algorithm.load(model_file, env=venv, device=device, tensorboard_log=tensorboard, verbose=verbose)
        except Exception as err:  # SB3 raises many types for a bad or mismatched archive
            raise ValueError(f"--resume: could not load {model_file}: {type(err).__name__}: {err}") from None
        model.set_random_seed(cfg.run.seed)
        return model
    if norm:
        venv = VecNormalize(venv, **norm)
    kwargs = dict(cfg.algo.kwargs)
    policy = kwargs.pop("policy", "MlpPolicy")
    try:
        return algorithm(policy, venv, seed=cfg.run.seed, device=device, tensorboard_log=tensorboard, verbose=verbose,
                         **kwargs)
    except Exception as err:  # e.g. a hyperparameter of the wrong type
        raise ValueError(f"could not build {cfg.algo.name.upper()} from the hyperparameters: "
                         f"{type(err).__name__}: {err}") from None


class CriticWarmup(BaseCallback):
    """Hold the actor (its weights and log σ) still for PPO's first ``rollouts`` updates, so that the
    critic is fitted to the returns of the policy that earlier stages made before the actor moves."""

    def __init__(self, rollouts: int) -> None:
        super().__init__()
        self.rollouts = int(rollouts)
        self.done = 0

    def _actor(self) -> list:
        return actor_parameters(self.model.policy)

    def _on_training_start(self) -> None:
        for p in self._actor():
            p.requires_grad_(self.done >= self.rollouts)

    def _on_rollout_end(self) -> None:  # called before each update
        if self.done >= self.rollouts:
            for p in self._actor():
                p.requires_grad_(True)
        self.done += 1

    def _on_step(self) -> bool:
        return True


def make_callbacks(cfg: RunConfig, folder: str, started: float | None = None, wall_offset: float = 0.0,
                   after_eval: BaseCallback | None = None) -> tuple[list[BaseCallback], TorqueEvalCallback | None]:
    """Critic warm-up, checkpoints every ``save_freq`` and evaluation in MuJoCo (the median torque ratio to
    pinv, saving ``best/``) every ``eval_freq`` env steps; ``after_eval`` runs after each evaluation
    (SB3's ``callback_after_eval``: it may read ``self.parent.last_median_ratio`` and stop training)."""
    run, n_envs, normalize = cfg.run, cfg.env.n_envs, cfg.env.normalize
    callbacks: list[BaseCallback] = [CriticWarmup(cfg.algo.critic_warmup)] if cfg.algo.critic_warmup else []
    if run.save_freq > 0:
        callbacks.append(CheckpointCallback(max(run.save_freq // n_envs, 1), os.path.join(folder, "checkpoints"),
                                            save_vecnormalize=True))
    if run.eval_freq <= 0:
        return callbacks, None
    eval_env = make_eval_env(cfg)
    if normalize:
        eval_env = VecNormalize(eval_env, training=False, norm_reward=False,
                                **{k: v for k, v in normalize.items() if k in ("clip_obs", "epsilon")})
    best = os.path.join(folder, "best")
    evaluation = TorqueEvalCallback(eval_env, run.eval_seeds, pinv_torques(lambda: make_plain_env(cfg), run.eval_seeds),
                                    best_metric=run.best_metric, save_best=lambda model: save_agent(model, best, cfg),
                                    started=started, wall_offset=wall_offset, hold=cfg.action_spec().hold,
                                    callback_on_new_best=SaveAgentCallback(best, cfg), callback_after_eval=after_eval,
                                    eval_freq=max(run.eval_freq // n_envs, 1), log_path=folder, deterministic=True,
                                    verbose=run.verbose)
    return [*callbacks, evaluation], evaluation


def rollout_size(model: BaseAlgorithm) -> int:
    """Env steps per collection: PPO's whole rollouts of n_steps × n_envs; one step of every env otherwise."""
    return getattr(model, "n_steps", 1) * model.n_envs


def rounded_timesteps(model: BaseAlgorithm, requested: int) -> int:
    """The env steps ``model.learn(requested)`` takes: ``requested`` rounded up to whole collections."""
    rollout = rollout_size(model)
    return -(-requested // rollout) * rollout


def learn(model: BaseAlgorithm, cfg: RunConfig, callbacks: list[BaseCallback], reset_num_timesteps: bool,
          progress_bar: bool) -> bool:
    """``model.learn`` for ``algo.n_timesteps`` (0: nothing); True if Ctrl-C stopped it. Where whole rollouts
    round the count up, one line says so, with the real number."""
    requested = cfg.algo.n_timesteps
    if requested <= 0:  # imitation only
        return False
    steps = rounded_timesteps(model, requested)
    if steps != requested:
        print(f"-n {requested:,}: {cfg.algo.name.upper()} collects {rollout_size(model):,} env steps at a time "
              f"(n_steps × n_envs), so this run trains {steps:,} env steps", flush=True)
    with GracefulInterrupt() as interrupt:
        try:
            model.learn(total_timesteps=steps,  # what SB3 would train anyway: its progress bar then ends at 100 %
                        callback=CallbackList([StopOnInterrupt(interrupt), *callbacks]),
                        reset_num_timesteps=reset_num_timesteps, progress_bar=progress_bar,
                        tb_log_name=cfg.algo.name.upper())
        except KeyboardInterrupt:  # a second Ctrl-C: stop at once, still save
            return True
        except (BrokenPipeError, SystemExit):  # stdout's reader (`| tee`) died of the same Ctrl-C;
            if not interrupt.requested:       # rich's progress bar turns that into SystemExit(1)
                raise
            silence(sys.stdout)
    return interrupt.requested


def close_quietly(venv: VecEnv) -> None:
    """Close a VecEnv whose workers may already be gone."""
    try:
        venv.close()
    except (BrokenPipeError, EOFError, ConnectionResetError, OSError):
        pass
