"""The off-line optimum as a policy: a cached null-speed profile replayed in MuJoCo."""

from __future__ import annotations

import os
import sys
import time

import gymnasium as gym
import numpy as np

from envs.twin import Twin
from policies.base import Policy, unwrap
from policies.optimal.basis import agent_step_basis
from policies.optimal.cache import (
    DEFAULT_CACHE,
    PLANS,
    CachedProfile,
    load_cache,
    measure,
    store_results,
    task_key,
    user_cache_path,
)
from policies.optimal.solver import ProfileSolver, SolverConfig


def plan_actions(plans: np.ndarray, null: np.ndarray, nu_max: float, action_size: int) -> np.ndarray:
    """Env actions [B × action_size] of one agent step of B plans [B × C]: the null speed s [rad/s] as s n/ν_max
    (``null`` [B×3], the unit null vectors), and in the ``path`` modes the plan's path action (its channels after
    the first, clipped to ±1) after it."""
    plans = np.asarray(plans, dtype=float).reshape(len(null), -1)
    speed = plans[:, 0:1] * null / nu_max
    if action_size == null.shape[1]:
        return speed
    actions = np.zeros((len(null), action_size))
    actions[:, :null.shape[1]] = speed
    actions[:, null.shape[1]:null.shape[1] + plans.shape[1] - 1] = np.clip(plans[:, 1:], -1.0, 1.0)
    return actions


def plan_action(env: gym.Env, plan: np.ndarray | float) -> np.ndarray:
    """:func:`plan_actions` of the bound ``SpaceManipulator-v0`` (unwrapped) at its current step, for one plan
    value: s (a scalar), or [C] the null speed then the path action (C = 1 + the env's ``path_axes``)."""
    return plan_actions(np.atleast_1d(plan)[None], env.null_vector()[None], env.settings.nu_max,
                        env.action_space.shape[0])[0]


class NullProfilePolicy(Policy):
    """Replays a profile, one value per agent step: the null speed s(t_k) [rad/s] as action s_k n(q_k)/ν_max
    ([T]), or in the ``path`` modes the null speed and the path action ([T × C], :func:`plan_action`)."""

    name = "optimal"

    def __init__(self, speeds: np.ndarray) -> None:
        super().__init__()
        self.speeds = np.asarray(speeds, dtype=float)

    def _action(self, observation: np.ndarray) -> np.ndarray:
        env = self._bound_env()
        return plan_action(env, self.speeds[min(env.step_count, len(self.speeds) - 1)])


class OptimalControl(NullProfilePolicy):
    """The optimized profile for whatever task the bound env holds, from a cache.

    On ``reset(env)`` it looks the task up (keyed by ``task_key(env, plan)``) in ``cache_path`` and
    then in the user cache; if missing and ``solve_missing`` is set, it solves it on the twin
    (seconds) and stores it in the user cache, never in the shipped one.

    Args:
        cache_path: the cache to read first (default: the shipped one).
        solve_missing: solve tasks found in neither cache (else ``reset`` raises ``KeyError``).
        config: the solver's settings for missing tasks.
        user_cache: where solved tasks go (default: :func:`~policies.optimal.cache.user_cache_path`).
        plan: whose optimum it replays (``policies.optimal.cache.PLANS``): "controller", the one for the
            env as its controller models it; "nominal", the MJCF robot's (the shipped cache's, stale when
            the plant carries a payload); "plant", the one for the episode's true plant (an oracle).
    """

    name = "optimal"

    def __init__(self, cache_path: str = DEFAULT_CACHE, solve_missing: bool = True,
                 config: SolverConfig | None = None, user_cache: str | None = None, plan: str = "controller") -> None:
        super().__init__(np.zeros(1))
        if plan not in PLANS:
            raise ValueError(f"unknown plan {plan!r}; expected one of {PLANS}")
        self.cache_path = cache_path
        self.user_cache = user_cache or user_cache_path()
        self.solve_missing = solve_missing
        self.config = config or SolverConfig()
        self.plan = plan
        self.last_result: CachedProfile | None = None

    def check_caches(self) -> None:
        """Read both caches once: the shipped one must parse (:class:`~policies.optimal.cache.CacheError`),
        a user cache that does not is one warning line and counts as empty."""
        load_cache(self.cache_path, strict=self.cache_path != self.user_cache)
        load_cache(self.user_cache, strict=False)

    def lookup(self, key: str) -> CachedProfile | None:
        """The cached entry of ``key`` (the given cache first, then the user's), or None."""
        for path in dict.fromkeys((self.cache_path, self.user_cache)):
            entry = load_cache(path, strict=path != self.user_cache).get(key)
            if entry is not None:
                return CachedProfile(**entry)
        return None

    def reset(self, env: gym.Env) -> None:
        super().reset(env)
        key = task_key(env, self.plan)
        self.last_result = self.lookup(key)
        if self.last_result is None:
            if not self.solve_missing:
                raise KeyError(f"task {key} is not in the optimal-control caches {self.cache_path} and "
                               f"{self.user_cache}")
            self.last_result = self._solve(env)
        self.speeds = agent_step_basis(self.last_result.n_coef, self.env.settings) @ np.asarray(
            self.last_result.coefficients)

    def _solve(self, env: gym.Env) -> CachedProfile:
        """Solve the env's task for ``plan`` on its twin and measure it on a private env of that plan, so
        that the caller's env keeps its state and episode; the result goes to the user cache."""
        base = unwrap(env)

        def say(line: str) -> None:
            print(f"optimal: {line}", file=sys.stderr, flush=True)

        started = time.perf_counter()
        say(f"solving a task missing from the caches on the twin ({self.config.restarts} starts; a first run "
            f"compiles first, once)")
        kwargs = {**base.constructor_kwargs, "render_mode": None}
        if base.path_axes:  # the cache holds the card mode's profiles (its keys leave the action's form out)
            kwargs["action_mode"] = "null_speed"
        options = base.replay_options()
        if self.plan != "controller":  # the plan's env: no model error in its settings, the plant's in options
            kwargs.update(base.settings.nominal().as_dict())
            if self.plan == "nominal":
                options = {"q0": base.task.q0, "target": base.task.target}
        scratch = type(base)(**kwargs)
        scratch.reset(options=options)
        solver = ProfileSolver(Twin.from_env(scratch), self.config)
        solution = solver.solve(solver.fine.tasks(base.task.q0[None], base.task.target[None]), log=say)[0]
        result = measure(scratch, solution, seed=None)
        scratch.close()
        os.makedirs(os.path.dirname(os.path.abspath(self.user_cache)), exist_ok=True)
        store_results(self.user_cache, [result])
        say(f"solved: {result.episode_torque:.1f} N·m·s in MuJoCo, {result.episode_torque / result.pinv_torque:.3f} "
            f"× pinv ({time.perf_counter() - started:.1f} s); stored in {self.user_cache}")
        return result
