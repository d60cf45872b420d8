"""The batched multi-start solver of null-speed profiles on the twin: the stand-in for the paper's SCGRA (§4.2).

For one task, the null-speed profile s(t) [rad/s] along the unit null vector n(q) of J* is a
clamped cubic B-spline (``policies.optimal.basis``); at agent step k the action is s_k n(q_k)/ν_max,
which the env ramps to over the step. The redundancy is one-dimensional (3 joints, 2-D hand task),
so one direction suffices.

**Solved on the twin, batched.** :class:`ProfileSolver` minimizes the episode torque of many tasks ×
restarts at once on the twin (``envs.twin``), with the kernel's exact forward-mode gradients through
the whole closed loop and a per-row L-BFGS with its own Armijo backtracking
(:class:`~policies.optimal.lbfgs.BatchedLBFGS`), so that one hard task never holds up the batch. The
objective is the twin's smooth torque ∫Σ(√(τ² + ε²) − ε)dt plus penalties on hand errors beyond 80 %
of the env's success limits (``envs.kernel.profile_objective``). The optimum branches (different
final arm configurations and base rotations), so every task gets ``restarts`` starts: the zero
profile (pinv), the reaction-null-space profile (``rns``, least-squares fitted), a caller's guess,
and random profiles. It runs in two phases:

1. every restart on the twin with a coarser control tick (``coarse_control_dt``; the torque of the
   same profile changes by about 0.1 %, at a tenth of the cost);
2. the ``keep`` best restarts of each task refined on the exact twin (the env's 5 ms tick).

What a cache or a training set stores is the MuJoCo replay's torque (``policies.optimal.cache``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from envs.twin import Outcome, Twin
from policies.optimal.basis import agent_step_basis
from policies.optimal.config import SolverConfig
from policies.optimal.lbfgs import BatchedLBFGS

#: The fraction of the env's success limits past which the objective's error penalty starts.
ERROR_ALLOWANCE = 0.8


#: The fraction of the largest-error limit past which the penalty starts in the ``path`` modes: their correction
#: keeps |δ| below ``path_margin`` by construction (``envs.kernel.path``), so the penalty guards the tracking only.
PATH_MAX_ALLOWANCE = 0.95


def objective_weights(twin: Twin, error_weight: float) -> np.ndarray:
    """The kernel objective's weights [3]: the error penalty's weight and the final and largest hand
    errors [m] it allows (:data:`ERROR_ALLOWANCE` of the env's success limits; the largest error's
    :data:`PATH_MAX_ALLOWANCE` in the ``path`` modes)."""
    s = twin.settings
    max_allowance = PATH_MAX_ALLOWANCE if twin.channels > 1 else ERROR_ALLOWANCE
    return np.array([error_weight, ERROR_ALLOWANCE * s.success_final_error, max_allowance * s.success_max_error])


def profiles(basis: np.ndarray, coefficients: np.ndarray, channels: int) -> np.ndarray:
    """The profiles of coefficient rows [B × P·C] (``envs.kernel.profile_objective``'s layout): [B × n_steps] null
    speeds for one channel, [B × n_steps × C] for C."""
    coefficients = np.asarray(coefficients, dtype=float).reshape(len(coefficients), -1)
    if channels == 1:
        return coefficients @ basis.T
    return np.einsum("kp,bpc->bkc", basis, coefficients.reshape(len(coefficients), basis.shape[1], channels))


@dataclass
class Solution:
    """The solver's best profile for one task.

    Attributes:
        coefficients: [n_coef] B-spline coefficients [rad/s].
        twin_torque: its episode torque in the exact twin [N·m·s].
        twin_success: whether the twin episode met the env's success conditions.
        restart: index of the winning start; ``kind`` its type (see :data:`RESTART_KINDS`).
        candidates: every kept restart's (coefficients, twin torque, success, restart, kind), best first.
    """

    coefficients: np.ndarray
    twin_torque: float
    twin_success: bool
    restart: int
    kind: str
    candidates: list[tuple[np.ndarray, float, bool, int, str]] = field(default_factory=list, repr=False)


class ProfileSolver:
    """Batched multi-start optimizer of null-speed profiles on the twin.

    Args:
        twin: the exact twin (the env's settings and the controller's model); phase 1 uses it at
            ``config.coarse_control_dt``.
        config: :class:`SolverConfig`.
    """

    def __init__(self, twin: Twin | None = None, config: SolverConfig | None = None) -> None:
        self.fine = twin or Twin()
        self.config = config or SolverConfig()
        self.settings = self.fine.settings
        coarse_dt = max(self.config.coarse_control_dt, self.settings.control_dt)
        coarse = self.fine.with_tick(coarse_dt)
        self.coarse = coarse if coarse.settings != self.settings else self.fine
        self.basis = agent_step_basis(self.config.n_coef, self.settings)
        #: A profile's channels: the null speed, then the ``path`` modes' path action (``Twin.channels``).
        self.channels = self.fine.channels
        self.weights = objective_weights(self.fine, self.config.error_weight)
        self.evaluations = 0

    # -------------------------------------------------------------------- objective
    def objective(self, twin: Twin, tasks: np.ndarray, coefficients: np.ndarray, states: np.ndarray | None = None,
                  grad: bool = True, basis: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """(f [B], ∂f/∂c [B×P] or None) for coefficient rows [B×P] (basis: the solver's unless given)."""
        self.evaluations += 1
        f, g, _ = twin.objective(tasks, self.basis if basis is None else basis, coefficients, self.weights, states,
                                 gradient=grad)
        return f, g

    def minimize(self, twin: Twin, tasks: np.ndarray, x0: np.ndarray, evals: int, states: np.ndarray | None,
                 basis: np.ndarray | None = None) -> BatchedLBFGS:
        """``evals`` batched evaluations of L-BFGS from ``x0`` [B×P]; the optimizer (its ``x``, ``f``)."""
        f0, g0 = self.objective(twin, tasks, x0, states, basis=basis)
        opt = BatchedLBFGS(x0, f0, np.nan_to_num(g0), memory=self.config.memory, bound=self.config.bound)
        for _ in range(evals - 1):
            f, g = self.objective(twin, tasks, opt.ask(), states, basis=basis)
            opt.tell(f, g)
        return opt

    def replay(self, twin: Twin, tasks: np.ndarray, coefficients: np.ndarray, states: np.ndarray | None = None,
               basis: np.ndarray | None = None) -> Outcome:
        """The twin episodes of profiles ``coefficients`` [B × P·C] (forward only)."""
        speeds = profiles(self.basis if basis is None else basis,
                          np.asarray(coefficients, dtype=float).reshape(len(tasks), -1), self.channels)
        return twin.rollout(tasks, speeds, None if states is None else states.copy())

    # ----------------------------------------------------------------------- starts
    def rns_coefficients(self, tasks: np.ndarray, states: np.ndarray | None = None,
                         basis: np.ndarray | None = None) -> np.ndarray:
        """Least-squares B-spline fit [B×P] of the null speed ``rns`` commands (on the coarse twin)."""
        from policies.reaction_null_space import ReactionNullSpace

        law = ReactionNullSpace()
        speeds = law.twin_speeds(self.coarse, tasks, states)
        basis = self.basis if basis is None else basis
        first = 0 if states is None else int(states["step"].min())
        return np.linalg.lstsq(basis[first:], speeds[:, first:].T, rcond=None)[0].T.copy()

    def starts(self, tasks: np.ndarray, initial: np.ndarray | None = None, states: np.ndarray | None = None,
               task_seeds: list[int | None] | None = None, basis: np.ndarray | None = None
               ) -> tuple[np.ndarray, list[str]]:
        """Start coefficients [B × restarts × P·C] and each start's kind.

        Each task's random starts come from its own generator, seeded by (``config.seed``, its task
        seed), so a task's result does not depend on the batch it is solved in. With C > 1 channels (the
        ``path`` modes) the null speed's starts are these, and the path action starts at zero except in the
        random starts (uniform in ±``config.path_scale``, drawn after the null speed's); ``initial`` is
        [B × P] (the null speed) or [B × P·C].
        """
        c, C = self.config, self.channels
        basis = self.basis if basis is None else basis
        B, n = len(tasks), basis.shape[1]
        kinds = ["zero", "rns"] + (["initial"] if initial is not None else [])
        kinds += ["random"] * (c.restarts - len(kinds))
        kinds = kinds[:c.restarts]
        x = np.zeros((B, c.restarts, n * C))
        null = x[:, :, 0::C]  # a view: the null speed's coefficients
        null[:, 1] = np.clip(self.rns_coefficients(tasks, states, basis), -c.bound, c.bound)
        if initial is not None and c.restarts > 2:
            initial = np.asarray(initial, dtype=float).reshape(B, -1)
            (null if initial.shape[1] == n else x)[:, 2] = np.clip(initial, -c.bound, c.bound)
        randoms = [i for i, kind in enumerate(kinds) if kind == "random"]
        scales = np.array([c.random_scales[j % len(c.random_scales)] for j in range(len(randoms))])
        for b, seed in enumerate(task_seeds if task_seeds is not None else range(B)):
            rng = np.random.default_rng([c.seed, 0 if seed is None else int(seed) + 1])  # 0: the reference task
            null[b, randoms] = rng.uniform(-1.0, 1.0, (len(randoms), n)) * scales[:, None]
            for channel in range(1, C):
                x[b, randoms, channel::C] = rng.uniform(-c.path_scale, c.path_scale, (len(randoms), n))
        return x, kinds

    # ------------------------------------------------------------------------ solve
    def solve(self, tasks: np.ndarray, initial: np.ndarray | None = None, states: np.ndarray | None = None,
              task_seeds: list[int | None] | None = None, log: Callable[[str], None] | None = None
              ) -> list[Solution]:
        """The best profile of each task (from its start, or from ``states`` mid-episode).

        Args:
            tasks: B tasks (``envs.kernel.TASK_DTYPE``).
            initial: [B×n_coef] optional guesses, one start each ([B × n_coef·C] with C channels).
            states: optional mid-episode twin states [B] (e.g. ``Twin.state_from_env``); the profile's
                steps before each row's step are then unused.
            task_seeds: the tasks' seeds, which seed their random starts (default: 0 … B − 1).
            log: called with one line as each phase ends (None: silent).
        """
        c = self.config
        B, R, K = len(tasks), c.restarts, c.keep
        started = time.perf_counter()
        x0, kinds = self.starts(tasks, initial, states, task_seeds)
        rows = np.repeat(np.arange(B), R)
        rep_states = None if states is None else states[rows]
        coarse = self.minimize(self.coarse, tasks[rows], x0.reshape(B * R, -1), c.coarse_evals, rep_states)
        if log is not None:
            log(f"phase 1: {R} starts × {B} task(s) on the {1e3 * self.coarse.settings.control_dt:g} ms twin, "
                f"{c.coarse_evals} evaluations ({time.perf_counter() - started:.1f} s)")
        f_coarse = coarse.f.reshape(B, R)
        best = np.argsort(f_coarse, axis=1, kind="stable")[:, :K]  # [B×K] restart indices
        pick = (np.arange(B)[:, None] * R + best).reshape(-1)
        x1 = coarse.x[pick]
        rows_k = np.repeat(np.arange(B), K)
        fine_states = None if states is None else states[rows_k]
        if c.fine_evals > 0:
            x1 = self.minimize(self.fine, tasks[rows_k], x1, c.fine_evals, fine_states).x
        out = self.replay(self.fine, tasks[rows_k], x1, fine_states)
        if log is not None:
            log(f"phase 2: the best {K} of each refined on the exact {1e3 * self.fine.settings.control_dt:g} ms twin, "
                f"{c.fine_evals} evaluations ({time.perf_counter() - started:.1f} s in all)")
        torque = out.torque.reshape(B, K)
        success = out.success.reshape(B, K)
        solutions = []
        for i in range(B):
            order = sorted(range(K), key=lambda k: (not bool(success[i, k]), float(torque[i, k])))
            cands = [(x1[i * K + k].copy(), float(torque[i, k]), bool(success[i, k]), int(best[i, k]),
                      kinds[int(best[i, k])]) for k in order]
            coef, tq, ok, restart, _ = cands[0]
            solutions.append(Solution(coefficients=coef, twin_torque=tq, twin_success=ok, restart=restart,
                                      kind=kinds[restart], candidates=cands))
        return solutions
