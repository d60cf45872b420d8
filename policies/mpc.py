"""``mpc``: receding-horizon control of the null-space speed, planned on the twin from the measured MuJoCo state.

The redundancy is one null speed s(t) along the unit null vector n(q) of J*; a plan is s at the end
of every agent step left (the action is s_k n(q_k)/ν_max, as the off-line optimum replays it).

* **The first decision**, at the episode's start before the arm moves, picks the branch: the
  solver's candidates (``policies.optimal.ProfileSolver``) evaluated in one batched call on the
  twin: the network's plan (the learned agent rolled out on the twin, fitted to the optimum's
  12-coefficient B-spline family; in ``mpc-path`` the path-mode agent's null speed and path
  action), the zero profile (pinv), the ``rns`` profile and random starts; all refined on the
  coarse twin, the best two on the exact one, the best feasible kept.
* **Every ``every`` agent steps after it** the plan is re-planned from the env's state
  (``Twin.state_from_env``: MuJoCo's base attitude and centre of mass, the controller's q_d, q̇_d
  and ν): K L-BFGS iterations (or as many as a wall-time budget allows) on corrections
  s = plan + B_k x, with B_k a clamped cubic B-spline over the steps left, [t_k, T], started at
  x = 0 (the previous plan, shifted: the warm start). The horizon shrinks to the episode's end.
  The re-planning twin's chain is the env's ``controller_model`` at that decision: with
  ``controller_model="estimated"`` it carries the current payload estimate, so the plan follows
  the mass the controller has measured. The first plan, before the hand moves, is made for what the
  model carries then (nothing, for an estimate); once the estimate has moved by more than
  ``resolve_kg`` and beyond its own noise, the next decision solves the plan afresh from the
  measured state (the first plan's candidates and the current plan, on the twin of the new model)
  instead of correcting it.

**Why corrections on a spline over [t_k, T].** The basis follows the horizon as it shrinks, so the
knots stay dense where there is still something to plan (at the end, every step has its own
coefficient, up to ``n_coef``), and a plan never loses resolution the way a fixed spline over
[0, T] does when only its last few coefficients are left. Parametrizing the correction, not the
plan, makes the warm start exact (x = 0 *is* the previous plan, no re-fit), so K = 0 replays the
first plan, and L-BFGS accepts only steps that lower the twin's objective: no decision raises it
over its start.

``every = 0`` plans once, at the start: the network's plan refined on the twin. Each decision's wall time is kept in ``decision_seconds`` (the first one of each episode
first).
"""

from __future__ import annotations

import hashlib
import os
import time
from dataclasses import dataclass, fields, replace
from typing import Any

import gymnasium as gym
import numpy as np

from envs.twin import Twin
from policies.base import Policy, unwrap
from policies.optimal.basis import agent_step_basis, horizon_basis
from policies.optimal.lbfgs import BatchedLBFGS
from policies.optimal.policy import plan_action
from policies.optimal.solver import ProfileSolver, SolverConfig, profiles


@dataclass(frozen=True)
class MPCConfig:
    """Settings of :class:`MPC` (``mpc:key=value,...`` on the command line).

    Args:
        iterations: K, L-BFGS objective-and-gradient evaluations per re-plan (0: replay the first plan).
        budget_ms: a wall-time budget per re-plan [ms] instead of K (0: use K).
        every: re-plan every N agent steps (0: plan once, at the start).
        n_coef: coefficients of the correction spline over the steps left (≥ 4).
        control_dt: the re-planning twin's control tick [s] (the env's 5 ms is exact).
        network: the learned agent whose plan is a first-plan candidate ("" for none, "shipped" for
            the shipped one, or a model folder): for ``mpc-path``, "shipped" is the shipped path-mode agent
            (``ppo-path``), whose plan has the path too (:meth:`MPCPath.shipped_network`).
        first_restarts: the first plan's starts besides the network's (zero, rns, random).
        first_evals: the first plan's batched evaluations on the coarse twin (``SolverConfig.coarse_evals``).
        limit_weight: under a ``torque_limit``, the twin objective's weight [1/(N·m)] on ∫Σ relu(|τᵢ| − limᵢ)² dt,
            the torque the plan asks beyond the limit (``envs.kernel.profile_objective``; 0: none): the twin
            keeps ideal tracking where the plant saturates, so plans below the limit are the ones it models
            (1: chosen among 0.01–10 on validation seeds 0–29 at 30 N·m).
        resolve_kg: re-solve the whole plan from the measured state (the first plan's solver, with
            the current plan among its starts) when the payload the controller's model carries
            (``env.payload_estimate``) has moved by more than this [kg], and by more than
            :data:`RESOLVE_SIGMAS` of its standard error, since the plan was solved (0: never); with a
            fixed model it never moves.
    """

    iterations: int = 10
    budget_ms: float = 0.0
    every: int = 1
    n_coef: int = 8
    control_dt: float = 0.005
    network: str = "shipped"
    first_restarts: int = 8
    first_evals: int = 50
    resolve_kg: float = 5.0
    limit_weight: float = 1.0

    def __post_init__(self) -> None:
        for name in ("iterations", "every", "n_coef", "first_restarts", "first_evals"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"mpc: {name} must be a non-negative integer, got {value!r}")
        if self.n_coef < 4:
            raise ValueError(f"mpc: n_coef must be at least 4 (a cubic B-spline), got {self.n_coef}")
        if self.first_restarts < 2:
            raise ValueError(f"mpc: first_restarts must be at least 2 (zero and rns), got {self.first_restarts}")
        for name in ("budget_ms", "control_dt", "resolve_kg", "limit_weight"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value < 0:
                raise ValueError(f"mpc: {name} must be a non-negative number, got {value!r}")
        if self.control_dt <= 0:
            raise ValueError(f"mpc: control_dt must be positive, got {self.control_dt!r}")

    @classmethod
    def parse(cls, text: str, base: "MPCConfig | None" = None) -> "MPCConfig":
        """``"iterations=5,every=2"`` → ``base`` (default: the defaults) with those keys changed (``""``: ``base``).

        Raises:
            ValueError: naming an unknown key or a bad value.
        """
        values: dict[str, Any] = {}
        types = {f.name: f.type for f in fields(cls)}
        for part in (p.strip() for p in text.split(",") if p.strip()):
            key, sep, value = part.partition("=")
            key = key.strip().replace("-", "_")
            if not sep or key not in types:
                raise ValueError(f"mpc options are key=value pairs of {', '.join(types)}; got {part!r}")
            kind = {"int": int, "float": float, "str": str}[str(types[key])]
            try:
                values[key] = kind(value.strip())
            except ValueError:
                raise ValueError(f"mpc: {key} must be {kind.__name__}, got {value.strip()!r}") from None
        return replace(base or cls(), **values)


#: How many of the payload estimate's standard errors a change must exceed to re-solve the plan.
RESOLVE_SIGMAS = 3.0


def _task_seed(task: Any) -> int:
    """A seed for a task's random starts from its start angles and target (reproducible, batch-free)."""
    payload = np.round(np.concatenate([task.q0, task.target]), 12).tobytes()
    return int.from_bytes(hashlib.sha256(payload).digest()[:4], "little")


def correct_plans(twin: Twin, tasks: np.ndarray, states: np.ndarray, plans: np.ndarray, basis: np.ndarray,
                  weights: np.ndarray, iterations: int, memory: int, bound: float, deadline: float | None = None
                  ) -> tuple[np.ndarray, int]:
    """Re-plans of B rows from ``states``: L-BFGS on corrections s = plan + basis @ x, from x = 0.

    Args:
        tasks, states: [B] twin tasks and (mid-episode) states; not changed.
        plans: [B × n_steps] the plans to correct (rad/s), or [B × n_steps × C] profiles of C channels (the
            ``path`` modes: the null speed, then the path action).
        basis: [n_steps × P] the corrections' family (``horizon_basis`` over the steps left), for each channel.
        weights: the solver objective's weights (``ProfileSolver.weights``).
        iterations: objective-and-gradient evaluations (K), unless ``deadline`` is given.
        memory, bound: the L-BFGS's memory and coefficient bound.
        deadline: a ``time.perf_counter()`` time to iterate until instead of K.

    Returns:
        (the corrected plans, as ``plans``, each row changed only where the twin scores it lower;
        the evaluations made).
    """
    channels = plans.shape[2] if plans.ndim == 3 else 1
    x0 = np.zeros((len(tasks), basis.shape[1] * channels))
    f0, g0, _ = twin.objective(tasks, basis, x0, weights, states, offsets=plans)
    if not np.isfinite(f0).any():  # no correction can help plans the twin says diverge from here
        return plans, 0
    opt = BatchedLBFGS(x0, f0, g0, memory=memory, bound=bound)
    evaluations = 0
    while (time.perf_counter() < deadline) if deadline is not None else evaluations < iterations:
        f, g, _ = twin.objective(tasks, basis, opt.ask(), weights, states, offsets=plans)
        opt.tell(f, g)
        evaluations += 1
    better = opt.f < f0
    if not evaluations or not better.any():
        return plans, evaluations
    corrected = plans + profiles(basis, opt.x, channels)
    return np.where(better.reshape((-1,) + (1,) * (plans.ndim - 1)), corrected, plans), evaluations


class MPC(Policy):
    """Receding-horizon control on the twin (see the module docstring).

    Args:
        config: :class:`MPCConfig` (or pass its fields as keyword arguments).
    """

    name = "mpc"

    def __init__(self, config: MPCConfig | None = None, **options: Any) -> None:
        super().__init__()
        self.config = replace(config or MPCConfig(), **options)
        self.agent = None
        if self.config.network:
            from policies.learned import LearnedPolicy
            from policies.twin_rollout import require_twin_spec

            path = self.shipped_network() if self.config.network == "shipped" else os.path.expanduser(self.config.network)
            self.agent = LearnedPolicy(path)
            try:
                require_twin_spec(self.agent.spec)
            except ValueError as err:
                raise ValueError(f"mpc cannot plan with {self.agent.path}: {err}") from None
        self.decision_seconds: list[float] = []
        self.evaluations: list[int] = []  # each re-plan's objective-and-gradient evaluations
        self.speeds = np.zeros(1)
        self.first_kind = ""
        self.planned_payload = 0.0  # [kg] the payload of the model the plan was last solved for
        self._key: Any = None
        self._twin: Twin | None = None
        self._planner: Twin | None = None
        self._solver: ProfileSolver | None = None

    def shipped_network(self) -> str:
        """The model folder of ``network="shipped"``: the shipped ``ppo``."""
        from policies.learned import DEFAULT_MODEL_DIR

        return DEFAULT_MODEL_DIR

    # ------------------------------------------------------------------ twins
    def _bind_twins(self, env: Any) -> None:
        """The twins of the env's settings and controller model (built once per kind of env and model)."""
        key = (env.settings, env.controller_model.tobytes())
        if key != self._key:
            self._key = key
            self._twin = Twin.from_env(env)
            self._planner = self._twin.with_tick(self.config.control_dt)
            config = SolverConfig(restarts=self.config.first_restarts + (self.agent is not None),
                                  coarse_evals=self.config.first_evals)
            self._solver = ProfileSolver(self._twin, config)
            if self.config.limit_weight > 0 and np.isfinite(env.torque_limits).any():
                self._solver.weights = np.append(self._solver.weights, self.config.limit_weight)
        self.planned_payload = env.payload_estimate

    # ------------------------------------------------------------------ decisions
    def reset(self, env: gym.Env) -> None:
        super().reset(env)
        base = unwrap(env)
        if base.step_count != 0:
            raise RuntimeError("mpc plans from the episode's start; reset the env first")
        started = time.perf_counter()
        self._bind_twins(base)
        solver, twin = self._solver, self._twin
        state, task = twin.state_from_env(base)
        initial = None
        if self.agent is not None:
            from policies.twin_rollout import policy_rollout

            path_axes = self.agent.spec.path_axes
            if path_axes and path_axes != twin.channels - 1:
                raise ValueError(f"{self.name}: the network acts in the {self.agent.spec.action_mode!r} mode, the env in "
                                 f"{twin.settings.action_mode!r}")
            # a path agent plans both on the env's twin; a null-space agent its null speed on the card mode's
            rollout_twin = twin if path_axes or twin.channels == 1 else twin.with_action_mode("null_speed")
            plan = policy_rollout(self.agent.model.policy, self.agent.spec, self.agent.twin_normalizer(),
                                  rollout_twin, task)
            basis = agent_step_basis(solver.config.n_coef, twin.settings)
            initial = np.linalg.lstsq(basis, plan.plans[0], rcond=None)[0].reshape(1, -1)  # [P] or [P·C]
        solution = solver.solve(task, initial=initial, states=state, task_seeds=[_task_seed(base.task)])[0]
        self.first_kind = "network" if solution.kind == "initial" else solution.kind
        self.speeds = profiles(solver.basis, solution.coefficients[None], solver.channels)[0]
        self.decision_seconds.append(time.perf_counter() - started)

    def resolve(self) -> None:
        """Solve the plan afresh from the env's current state on the twin of the controller's current model:
        the first plan's solver, the current plan (fitted to its family over the steps left) as a start."""
        started = time.perf_counter()
        env = self._bound_env()
        self._bind_twins(env)
        solver, twin = self._solver, self._twin
        state, task = twin.state_from_env(env)
        k = env.step_count
        initial = np.linalg.lstsq(solver.basis[k:], self.speeds[k:], rcond=None)[0].reshape(1, -1)
        solution = solver.solve(task, initial=initial, states=state, task_seeds=[_task_seed(env.task)])[0]
        self.speeds = profiles(solver.basis, solution.coefficients[None], solver.channels)[0]
        self.decision_seconds.append(time.perf_counter() - started)

    def replan(self) -> None:
        """Correct the plan over the steps left from the env's current state (the module docstring), or
        :meth:`resolve` it when the model's payload has moved by more than ``resolve_kg``."""
        started = time.perf_counter()
        env, cfg = self._bound_env(), self.config
        moved = abs(env.payload_estimate - self.planned_payload)
        if cfg.resolve_kg > 0 and moved > max(cfg.resolve_kg, RESOLVE_SIGMAS * env.payload_estimate_std):
            self.resolve()
            return
        if not np.array_equal(self._planner.chain, env.controller_model):  # the controller's model moved on
            self._planner = self._planner.with_chain(env.controller_model)  # (a payload estimate): plan with it
        twin = self._planner
        state, task = twin.state_from_env(env)
        basis = horizon_basis(cfg.n_coef, twin.settings, env.step_count)
        config = self._solver.config
        plans, evaluations = correct_plans(twin, task, state, self.speeds[None], basis, self._solver.weights,
                                           cfg.iterations, config.memory, config.bound,
                                           deadline=started + cfg.budget_ms / 1e3 if cfg.budget_ms > 0 else None)
        self.speeds = plans[0]
        self.evaluations.append(evaluations)
        self.decision_seconds.append(time.perf_counter() - started)

    def _action(self, observation: np.ndarray) -> np.ndarray:
        env = self._bound_env()
        k = env.step_count
        every = self.config.every
        if k > 0 and every > 0 and k % every == 0:
            self.replan()
        return plan_action(env, self.speeds[min(k, len(self.speeds) - 1)])

    def __getstate__(self) -> dict[str, Any]:
        state = super().__getstate__()
        state.update(_key=None, _twin=None, _planner=None, _solver=None)  # rebuilt in the worker
        return state


class MPCPath(MPC):
    """``mpc`` in the ``path`` action mode (``mpc-path``): the plan has the null speed and the path action along and
    across the line (``envs.kernel.path``), every decision plans both on the twin (their gradients through the
    shifted reference), and the first plan's candidates are the network's plan, zero (pinv), rns and random paths.
    The network is the shipped path-mode agent (``ppo-path``, cloned from the path mode's optima) where it is
    shipped, so its candidate plans both the null speed and the path; a null-space network's plan has the path at
    zero.

    The env is made with :attr:`env_kwargs` (``action_mode="path"``, or ``action_mode`` given: ``"path_along"``, the
    along-line component alone); it acts in any ``path`` mode.

    Args:
        config: :class:`MPCConfig` (or its fields as keyword arguments).
        action_mode: the ``path`` mode of :attr:`env_kwargs`.
    """

    name = "mpc-path"
    env_kwargs = {"action_mode": "path"}
    #: ``mpc-path``'s defaults: the path triples the plan's coefficients, so the first plan spends its second on
    #: fewer starts and more evaluations, and the re-plans on fewer iterations of a 10 ms-tick twin.
    DEFAULTS = MPCConfig(iterations=10, control_dt=0.01, first_restarts=3, first_evals=200)

    def __init__(self, config: MPCConfig | None = None, action_mode: str = "path", **options: Any) -> None:
        from envs.settings import PATH_AXES

        if action_mode not in PATH_AXES:
            raise ValueError(f"mpc-path: action_mode must be one of {', '.join(PATH_AXES)}, got {action_mode!r}")
        self.env_kwargs = {"action_mode": action_mode}
        super().__init__(config or self.DEFAULTS, **options)

    def shipped_network(self) -> str:
        """The model folder of ``network="shipped"``: the shipped path-mode agent (``ppo-path``) where it is shipped
        and acts in this policy's mode, else the shipped ``ppo`` (its null-speed plan with the path at zero)."""
        from policies.registry import PATH_MODEL, PATH_MODEL_DIR

        if os.path.isfile(PATH_MODEL) and self.env_kwargs["action_mode"] == "path":
            return PATH_MODEL_DIR
        return super().shipped_network()

    def reset(self, env: gym.Env) -> None:
        if not unwrap(env).path_axes:
            raise ValueError('mpc-path plans the path action: make the env with gym.make("envs:SpaceManipulator-v0", '
                             'action_mode="path") (or "path_along")')
        super().reset(env)
