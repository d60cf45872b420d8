"""Off-line optimal null-space profile: the stand-in for the paper's SCGRA (§4.2).

For one task, the null-space speed s(t) [rad/s] along the unit null vector n(q) of J*
is a clamped cubic B-spline with ``n_coef`` coefficients over [0, T]. The coefficients
start from the best of zero (pinv) and a least-squares fit of the reaction-null-space
profile (``policies.reaction_null_space``), and minimize the env's own ``episode_torque`` under its success conditions (penalties on the
final and maximum hand error) with ``scipy.optimize.minimize`` (L-BFGS-B on
finite-difference gradients of deterministic rollouts, bounded by ν_max). The
redundancy is one-dimensional (3 joints, 2-D hand task), so one direction suffices.

The result is replayed as a time-indexed policy: at agent step k the action is
s(t_{k+1}) n(q)/ν_max, which the env ramps to over the step.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Callable

import gymnasium as gym
import numpy as np
from scipy.interpolate import BSpline
from scipy.optimize import minimize

from policies.base import Policy, rollout, unwrap

DEFAULT_CACHE = os.path.join(os.path.dirname(__file__), "pretrained", "optimal_cache.json")


def spline_basis(n_coef: int, duration: float, times: np.ndarray) -> np.ndarray:
    """Clamped cubic B-spline basis [len(times) × n_coef] on [0, duration]."""
    degree = 3
    inner = np.linspace(0.0, duration, n_coef - degree + 1)
    knots = np.r_[[0.0] * degree, inner, [duration] * degree]
    return BSpline.design_matrix(np.clip(times, 0.0, duration), knots, degree).toarray()


def agent_step_basis(n_coef: int, env: gym.Env) -> np.ndarray:
    """The basis [n_steps × n_coef] at the end of each agent step, where replay samples s(t)."""
    base = unwrap(env)
    return spline_basis(n_coef, base.duration, (np.arange(base.n_steps) + 1) * base.agent_dt)


class NullProfilePolicy(Policy):
    """Replays a null-speed profile s(t_k) [rad/s], one value per agent step."""

    name = "optimal"

    def __init__(self, speeds: np.ndarray) -> None:
        super().__init__()
        self.speeds = np.asarray(speeds, dtype=float)

    def _action(self, observation: np.ndarray) -> np.ndarray:
        env = self._bound_env()
        k = min(env.step_count, len(self.speeds) - 1)
        return self.speeds[k] * env.null_vector() / env.nu_max


@dataclass
class OptimizationResult:
    """What the optimizer found and how well it converged."""

    task_key: str
    n_coef: int
    coefficients: list[float]
    episode_torque: float
    pinv_torque: float
    success: bool
    evaluations: int
    iterations: int
    seconds: float
    history: list[float] = field(default_factory=list)  # best objective after each iteration
    message: str = ""

    @property
    def final_improvement(self) -> float:
        """Relative objective decrease over the last iteration (0 when converged)."""
        if len(self.history) < 2:
            return float("nan")
        return (self.history[-2] - self.history[-1]) / max(abs(self.history[-2]), 1e-12)


def task_key(env: gym.Env) -> str:
    """Hash of the task and every env setting that changes the rollout."""
    base = unwrap(env)
    payload = {
        "q0": np.round(base.task.q0, 12).tolist(),
        "target": np.round(base.task.target, 12).tolist(),
        "duration": base.duration, "agent_dt": base.agent_dt, "control_dt": base.control_dt,
        "nu_max": base.nu_max, "gains": [base.k_e, base.k_p, base.k_v],
        "timestep": float(base.model.opt.timestep), "params": [base.params.masses.tolist(),
                                                                base.params.inertias_zz.tolist(),
                                                                base.params.link_lengths.tolist(),
                                                                base.params.mount_offset],
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:16]


class ProfileOptimizer:
    """Optimizes the B-spline null-speed profile for the env's current task.

    Args:
        env: a ``SpaceManipulator-v0`` env already reset to the task.
        n_coef: B-spline coefficients (≥ 4).
        time_budget: wall-clock seconds; the search stops at the first iteration past it.
        fd_step: finite-difference step on the coefficients [rad/s].
        error_weight: penalty weight on hand error beyond 80 % of the success limits [N·m·s per cm²].
    """

    def __init__(self, env: gym.Env, n_coef: int = 12, time_budget: float = 170.0, fd_step: float = 2e-3,
                 error_weight: float = 1e3) -> None:
        if n_coef < 4:
            raise ValueError(f"n_coef must be at least 4 for a cubic B-spline, got {n_coef}")
        self.env = env
        self.base = unwrap(env)
        if self.base.task is None:
            raise RuntimeError("reset the env to a task before optimizing")
        self.options = {"q0": self.base.task.q0.copy(), "target": self.base.task.target.copy()}
        self.n_coef = n_coef
        self.time_budget = time_budget
        self.fd_step = fd_step
        self.error_weight = error_weight
        self.basis = agent_step_basis(n_coef, env)
        self.evaluations = 0

    def speeds(self, coefficients: np.ndarray) -> np.ndarray:
        """Null speed [rad/s] at the end of each agent step."""
        return self.basis @ coefficients

    def evaluate(self, coefficients: np.ndarray) -> tuple[float, dict[str, Any]]:
        """Objective (torque plus penalties) and the episode's final info."""
        self.evaluations += 1
        info = rollout(self.env, NullProfilePolicy(self.speeds(coefficients)), self.options)
        if info["diverged"]:
            return 1e6, info
        final_excess = max(0.0, info["final_hand_error"] - 0.8 * self.base.success_final_error)
        max_excess = max(0.0, info["max_hand_error"] - 0.8 * self.base.success_max_error)
        penalty = self.error_weight * ((100 * final_excess) ** 2 + (100 * max_excess) ** 2)
        return info["episode_torque"] + penalty, info

    def _start_from(self, coefficients: np.ndarray) -> tuple[float, np.ndarray]:
        x = np.clip(coefficients, -self.base.nu_max, self.base.nu_max)
        return self.evaluate(x)[0], x

    def rns_coefficients(self) -> np.ndarray:
        """Least-squares B-spline fit of the null speed that ``ReactionNullSpace`` commands on this task."""
        from policies.reaction_null_space import ReactionNullSpace

        expert = ReactionNullSpace()
        obs, _ = self.env.reset(options=self.options)
        expert.reset(self.env)
        speeds = []
        for _ in range(self.base.n_steps):
            speeds.append(expert.null_speed())
            obs, _, terminated, truncated, _ = self.env.step(expert.predict(obs)[0])
            if terminated or truncated:
                break
        speeds = np.asarray(speeds)
        return np.linalg.lstsq(self.basis[: len(speeds)], speeds, rcond=None)[0]

    def solve(self, initial: np.ndarray | None = None, callback: Callable[[float], None] | None = None) -> OptimizationResult:
        start = time.perf_counter()
        zero = np.zeros(self.n_coef)
        f_zero, info_zero = self.evaluate(zero)
        pinv_torque = info_zero["episode_torque"]
        # Start from the best of: zero (pinv), the reaction-null-space profile, the caller's guess.
        starts = [(f_zero, zero), self._start_from(self.rns_coefficients())]
        if initial is not None:
            starts.append(self._start_from(np.asarray(initial, dtype=float)))
        f0, x0 = min(starts, key=lambda pair: pair[0])
        history: list[float] = []
        best = {"x": x0.copy(), "f": f0}

        class _Budget(Exception):
            pass

        def objective(x: np.ndarray) -> float:
            if time.perf_counter() - start > self.time_budget:
                raise _Budget  # also mid line-search, so a task never overruns its budget by much
            f, _ = self.evaluate(x)
            if f < best["f"]:
                best.update(x=x.copy(), f=f)
            return f

        def on_iteration(_: Any) -> None:
            history.append(best["f"])
            if callback is not None:
                callback(best["f"])
            if time.perf_counter() - start > self.time_budget:
                raise _Budget

        bound = self.base.nu_max
        message = ""
        iterations = 0
        try:
            res = minimize(objective, x0, method="L-BFGS-B", bounds=[(-bound, bound)] * self.n_coef,
                           callback=on_iteration, options={"eps": self.fd_step, "maxiter": 200, "ftol": 1e-7})
            message, iterations = str(res.message), int(res.nit)
        except _Budget:
            message, iterations = "time budget reached", len(history)
        _, info = self.evaluate(best["x"])
        return OptimizationResult(task_key=task_key(self.env), n_coef=self.n_coef, coefficients=best["x"].tolist(),
                                  episode_torque=float(info["episode_torque"]), pinv_torque=float(pinv_torque),
                                  success=bool(info["success"]), evaluations=self.evaluations, iterations=iterations,
                                  seconds=time.perf_counter() - start, history=history, message=message)


class OptimalControl(NullProfilePolicy):
    """The optimized profile for whatever task the bound env holds, from a cache.

    On ``reset(env)`` it looks the task up in the JSON cache (keyed by :func:`task_key`)
    and, if missing and ``solve_missing`` is set, solves it (minutes) and stores it.
    """

    name = "optimal"

    def __init__(self, cache_path: str = DEFAULT_CACHE, solve_missing: bool = True, n_coef: int = 12,
                 time_budget: float = 170.0) -> None:
        super().__init__(np.zeros(1))
        self.cache_path = cache_path
        self.solve_missing = solve_missing
        self.n_coef = n_coef
        self.time_budget = time_budget
        self.last_result: OptimizationResult | None = None

    def reset(self, env: gym.Env) -> None:
        super().reset(env)
        key = task_key(env)
        cache = load_cache(self.cache_path)
        if key in cache:
            entry = cache[key]
            self.last_result = OptimizationResult(**entry)
        elif self.solve_missing:
            # Solve on a private copy so the caller's env keeps its state and episode.
            base = unwrap(env)
            scratch = type(base)(**{**base.constructor_kwargs, "render_mode": None})
            scratch.reset(options={"q0": base.task.q0, "target": base.task.target})
            self.last_result = ProfileOptimizer(scratch, self.n_coef, self.time_budget).solve()
            scratch.close()
            store_result(self.cache_path, self.last_result)
        else:
            raise KeyError(f"task {key} is not in the optimal-control cache {self.cache_path}")
        self.speeds = agent_step_basis(self.last_result.n_coef, self.env) @ np.asarray(self.last_result.coefficients)


def load_cache(path: str) -> dict[str, dict[str, Any]]:
    """The cache as {task_key: result dict}; empty if the file does not exist."""
    if not os.path.exists(path):
        return {}
    with open(path) as f:
        return json.load(f)


def store_result(path: str, result: OptimizationResult) -> None:
    """Add or replace one task's result in the cache file."""
    cache = load_cache(path)
    cache[result.task_key] = asdict(result)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w") as f:
        json.dump(cache, f, indent=1, sort_keys=True)
    os.replace(tmp, path)
