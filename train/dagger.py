"""DAgger on the twin solver's labels: the learner visits, the solver re-plans.

One round: the current actor (its mean action) drives the exact twin on a batch of
training tasks; at a few checkpoint steps k the batched solver (``policies.optimal``)
re-solves the rest of each episode from the state the learner reached, warm-started from
the task's stored optimum; the learner's own observations at steps k … k + span − 1 are
labelled with that plan's null speed (the plan's action at step k is exact; the later ones
are the plan's, applied to the learner's states, which stay close to the plan's over a
short span). The labels join the behaviour-cloning data, and the actor is refitted. In the ``path``
modes the solver re-plans the null speed and the path action, and labels both (the agent's ``path``
action).

With ``expert: mpc`` the label at a checkpoint is ``mpc``'s decision there instead: the learner's
own plan from its state (its twin rollout), corrected by K L-BFGS evaluations on a spline over the
steps left (``policies.mpc.correct_plans``), so the labels say how to improve what the learner
does rather than what the optimum of another branch would do.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Callable

import numpy as np

from envs.rules import OBS_NULL
from envs.twin import Twin
from policies.action_modes import ActionSpec, task_features
from policies.mpc import correct_plans
from policies.optimal import ProfileSolver, agent_step_basis, horizon_basis
from policies.optimal.solver import profiles
from policies.twin_rollout import actor_actions
from train.config import STAGE_MODES
from train.dataset import agent_labels

if TYPE_CHECKING:
    from stable_baselines3 import PPO

    from train.config import DaggerConfig


def dagger_labels(model: PPO, spec: ActionSpec, seeds: np.ndarray, coefficients: np.ndarray, config: DaggerConfig,
                  twin: Twin, solver: ProfileSolver | None = None, log: Callable[[str], None] = print
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(observations [M×31], labels [M]) at states the learner visits on ``seeds`` (with their
    stored optima ``coefficients`` [N×n_coef] as warm starts); in the ``path`` modes observations [M×35],
    labels [M×C] (``train.dataset.agent_labels``) and coefficients [N × n_coef·C]."""
    if spec.action_mode not in STAGE_MODES or spec.residual:
        raise ValueError(f"DAgger labels the {', '.join(STAGE_MODES)} action modes (non-residual)")
    if config.expert == "mpc" and spec.action_mode != "null_speed":
        raise ValueError("DAgger's 'mpc' expert labels the null_speed action mode")
    started = time.perf_counter()
    from train.imitation import normalizer_of

    solver = solver or ProfileSolver(twin, config.solver)
    normalizer = normalizer_of(model)
    tasks = twin.tasks_from_seeds([int(s) for s in seeds])
    task = task_features(tasks["q_start"], tasks["delta"]) if spec.task_features else None
    states: dict[int, np.ndarray] = {}
    observations = []
    state = twin.reset(tasks)
    while not twin.done(state).all():
        k = int(state["step"].min())
        if k in config.checkpoints:
            states[k] = state.copy()
        obs, _ = twin.observe(state, tasks)
        observations.append(obs)
        mean = actor_actions(model.policy, normalizer(spec.observe(obs.astype(np.float32), None, task)))
        action, _ = spec.mode_step(mean, None, obs[:, OBS_NULL:OBS_NULL + 3])
        twin.step(state, tasks, np.asarray(action, dtype=np.float32), ~twin.done(state))
    basis = agent_step_basis(solver.config.n_coef, twin.settings)
    channels = solver.channels
    actor = None
    if config.expert == "mpc":
        from policies.twin_rollout import CompiledActor

        actor = CompiledActor.from_policy(model.policy, spec, normalizer)
    obs_out, label_out = [], []
    for k, st in states.items():
        if actor is None:  # the solver re-plans the rest, warm-started from the task's optimum
            plans = solver.solve(tasks, initial=np.asarray(coefficients), states=st,
                                 task_seeds=[int(s) + 7919 * k for s in seeds])
            plan_speeds = profiles(basis, np.stack([p.coefficients for p in plans]), channels)  # [N×T(×C)]
        else:  # mpc corrects the learner's own plan from its state
            _, own = actor.rollout(twin, tasks, st.copy())
            plan_speeds, _ = correct_plans(twin, tasks, st, own, horizon_basis(config.mpc_coef, twin.settings, k),
                                           solver.weights, config.mpc_iterations, solver.config.memory,
                                           solver.config.bound)
        for j in range(k, min(k + config.span, basis.shape[0])):
            obs_out.append(observations[j])
            label_out.append(agent_labels(plan_speeds[:, j], twin.settings.nu_max))
    log(f"DAgger ({config.expert}): {len(seeds)} tasks × {len(states)} re-plans, {sum(len(x) for x in label_out)} labels, "
        f"{time.perf_counter() - started:.0f} s")
    return np.concatenate(obs_out).astype(np.float32), np.concatenate(label_out).astype(np.float32)
