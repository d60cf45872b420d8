"""``planner``: the learned policy's plan, refined at decision time by K twin-solver iterations.

At the episode's start the planner rolls the trained agent (``policies.LearnedPolicy``'s
SB3 actor, same observations and action mode) out in the twin from the env's state, fits
its null-speed profile with the optimum's B-spline family (least squares), and refines it
with K evaluations of the batched L-BFGS of ``policies.optimal`` on the twin (objective and
gradient each). The refined profile is then replayed in MuJoCo exactly as the ``optimal``
policy replays its cached optimum. K = 0 replays the fitted plan itself.

Each decision's wall time is kept in ``decision_seconds`` (milliseconds on the scoreboard).
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from envs.twin import Twin, TwinSettings
from policies.base import unwrap
from policies.learned import DEFAULT_MODEL_DIR, LearnedPolicy
from policies.optimal import NullProfilePolicy, ProfileSolver, SolverConfig, agent_step_basis
from policies.twin_rollout import policy_rollout, require_twin_spec


class Planner(NullProfilePolicy):
    """The learned plan plus K twin-solver iterations, once per episode.

    Args:
        iterations: K, objective-and-gradient evaluations of the refinement (0: the plan as is).
        model_path: the trained agent (default: the shipped one).
        control_dt: the planning twin's control tick [s] (the env's 5 ms is exact but 10× dearer).
        n_coef: B-spline coefficients of the plan.
        compile: compile the twin's tick (a one-off 0.5–1 min per process).
    """

    name = "planner"

    def __init__(self, iterations: int = 10, model_path: str = DEFAULT_MODEL_DIR, control_dt: float = 0.05,
                 n_coef: int = 12, compile: bool = True) -> None:
        super().__init__(np.zeros(1))
        if int(iterations) != iterations or iterations < 0:
            raise ValueError(f"iterations must be a non-negative integer, got {iterations!r}")
        self.iterations = int(iterations)
        self.agent = LearnedPolicy(model_path)
        try:
            require_twin_spec(self.agent.spec)  # at construction, not at the first episode
        except ValueError as err:
            raise ValueError(f"the planner cannot plan with {self.agent.path}: {err}") from None
        self.control_dt = float(control_dt)
        self.n_coef = int(n_coef)
        self.compile = bool(compile)
        self.decision_seconds: list[float] = []
        self.plan_coefficients: np.ndarray | None = None
        self._solver: ProfileSolver | None = None
        self._settings: TwinSettings | None = None

    def _planning_solver(self, env: Any) -> ProfileSolver:
        settings = TwinSettings.from_env(env)
        if self._solver is None or settings != self._settings:
            self._settings = settings
            self._solver = ProfileSolver(settings.with_tick(self.control_dt), SolverConfig(n_coef=self.n_coef), model=unwrap(env).model,
                                         compile=self.compile)
        return self._solver

    def reset(self, env: gym.Env) -> None:
        super().reset(env)
        base = unwrap(env)
        if base.step_count != 0:
            raise RuntimeError("the planner plans from the episode's start; reset the env first")
        started = time.perf_counter()
        solver = self._planning_solver(base)
        twin: Twin = solver.fine
        tasks = twin.tasks(base.task.q0[None], base.task.target[None])
        with torch.no_grad():
            plan = policy_rollout(self.agent.model.policy, self.agent.spec, self.agent.twin_normalizer(), twin, tasks)
        basis = agent_step_basis(self.n_coef, base)
        coefficients = np.linalg.lstsq(basis, plan.speeds[0].numpy(), rcond=None)[0]
        self.plan_coefficients = coefficients.copy()
        if self.iterations > 0:
            x0 = torch.as_tensor(coefficients[None], dtype=torch.float64)
            coefficients = solver.minimize(twin, tasks, x0, self.iterations, None).x[0].numpy()
        self.speeds = basis @ coefficients
        self.decision_seconds.append(time.perf_counter() - started)

    def __getstate__(self) -> dict[str, Any]:
        state = super().__getstate__()
        state["_solver"] = None  # compiled twins stay in their process
        return state
