"""The physical limit as a policy: a task's OCP torques (:mod:`policies.limit.cache`) replayed open loop in
MuJoCo, through the env's ``torque`` action mode."""

from __future__ import annotations

import os
import sys
from typing import Any

import gymnasium as gym
import numpy as np

from policies.base import Policy, unwrap
from policies.limit import cache as limit_cache


class LimitPolicy(Policy):
    """Replays the limit of whatever task the bound env holds: action τ_k / scale at the agent steps of
    interval k (the env in ``action_mode="torque"``, :attr:`env_kwargs`).

    On ``reset(env)`` it looks the task up (``policies.optimal.cache.task_key(env, "nominal")``) in
    problem ``problem`` of ``cache_path``, then of the user cache; if missing and ``solve_missing`` is set it
    solves it (CasADi + IPOPT, 10–60 s; ``pip install -e ".[limit]"``) into the user cache.

    Args:
        problem: the OCP (``policies.limit.cache.problem_config``: ``tube``, ``exact``, ``tube@L``); None:
            ``tube`` at the env's torque limit (``tube@L`` when every joint is limited to L, else ``tube``).
        cache_path: the cache to read first (default: the shipped one).
        solve_missing: solve tasks found in neither cache (else ``reset`` raises ``KeyError``).
        user_cache: where solved tasks go (default: :func:`policies.limit.cache.user_cache_path`).
        entry: one cache entry to replay on every task instead of a lookup (a sweep's solution).

    Its actions are float64 (τ / scale, within [−1, 1]), so that the env applies the cached torques to
    the last bit; an SB3-style caller that casts them to float32 moves them by ≤ 6e-8 relative.
    """

    name = "limit"
    #: The env settings it acts in (an evaluator builds its env with them).
    env_kwargs = {"action_mode": "torque"}

    def __init__(self, problem: str | None = None, cache_path: str = limit_cache.DEFAULT_CACHE,
                 solve_missing: bool = False, user_cache: str | None = None,
                 entry: dict[str, Any] | None = None) -> None:
        super().__init__()
        if problem is not None:
            limit_cache.problem_config(problem)  # refuses an unknown problem now, not at the first reset
        self.problem = problem
        self.cache_path = cache_path
        self.solve_missing = solve_missing
        self.user_cache = user_cache or limit_cache.user_cache_path()
        self._actions = np.zeros((0, 3))
        self._steps_per_interval = 1
        self._given = entry
        self.entry: dict[str, Any] | None = entry

    def problem_for(self, env: gym.Env) -> str:
        """The problem this policy replays on ``env`` (see ``problem``)."""
        if self.problem is not None:
            return self.problem
        limits = unwrap(env).torque_limits
        uniform = bool(np.all(limits == limits[0]))
        return limit_cache.problem_name("tube", float(limits[0])) if uniform else "tube"

    def reset(self, env: gym.Env) -> None:
        super().reset(env)
        base = self._bound_env()
        if not base.torque_mode:
            raise ValueError('the limit policy acts in action_mode="torque" (LimitPolicy.env_kwargs): make the env '
                             'with gym.make("envs:SpaceManipulator-v0", action_mode="torque")')
        from policies.optimal.cache import task_key

        name = self.problem_for(env)
        key = task_key(env, "nominal")
        entry = self._given or limit_cache.lookup(name, key, (self.cache_path, self.user_cache))
        if entry is None:
            if not self.solve_missing:
                raise KeyError(f"task {key} is not in the limit cache's problem {name!r} "
                               f"({self.cache_path}); solve_missing=True (--solve-missing) solves it")
            entry = self._solve(env, name)
        torques = np.asarray(entry["torques"], dtype=float)
        n_steps = base.settings.n_steps
        if n_steps % len(torques):
            raise ValueError(f"the cached limit has {len(torques)} intervals, which do not divide the env's "
                             f"{n_steps} agent steps")
        self._steps_per_interval = n_steps // len(torques)
        self._actions = torques / base.torque_scales
        self.entry = entry

    def _solve(self, env: gym.Env, name: str) -> dict[str, Any]:
        """Solve problem ``name`` on the bound env's task (on the MJCF's robot, as the cache's) into the user cache."""
        from policies.limit.build import solve_task_entry

        base = self._bound_env()
        print(f"limit: solving problem {name!r} for a task missing from the caches (CasADi + IPOPT, 10-60 s) ...",
              file=sys.stderr, flush=True)
        options = {"q0": base.task.q0.copy(), "target": base.task.target.copy()}
        entry = solve_task_entry(name, options, settings=base.settings)
        os.makedirs(os.path.dirname(self.user_cache), exist_ok=True)
        limit_cache.store(self.user_cache, name, [entry])
        return entry

    def _action(self, observation: np.ndarray) -> np.ndarray:
        env = self._bound_env()
        k = min(env.step_count // self._steps_per_interval, len(self._actions) - 1)
        return self._actions[k]

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """The action [3] as float64, clipped to [−1, 1] (see the class docstring)."""
        raw = self._action(observation)
        action = np.clip(raw, -1.0, 1.0)
        if not np.all(np.isfinite(action)):
            raise FloatingPointError(f"{self.name} produced a non-finite action {action.tolist()}")
        self.action_count += 1
        self.clip_count += int(np.any(action != raw))
        return action, state
