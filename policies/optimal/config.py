"""The solver's settings (pure Python: cheap to import, so command lines can check them first)."""

from __future__ import annotations

from dataclasses import dataclass

#: The kinds of start of a solve, in the order the solver makes them (``Solution.kind``).
RESTART_KINDS = ("zero", "rns", "initial", "random")


@dataclass(frozen=True)
class SolverConfig:
    """Settings of :class:`ProfileSolver` (see the module docstring).

    Args:
        n_coef: B-spline coefficients of the null-speed profile (≥ 4).
        restarts: starts per task (≥ 2): zero, rns, the caller's guess if any, then random.
        random_scales: half-widths [rad/s] of the uniform random starts, cycled.
        coarse_control_dt: control tick [s] of phase 1's twin.
        coarse_evals: batched evaluations in phase 1.
        keep: restarts per task refined in phase 2.
        fine_evals: batched evaluations in phase 2, on the exact twin.
        error_weight: penalty [N·m·s per cm²] on hand errors past 80 % of the success limits.
        memory: L-BFGS pairs per row.
        bound: |coefficient| bound [rad/s] (so |s(t)| ≤ bound).
        seed: seed of the random starts.
        path_scale: the ``path`` modes' random starts of the path action, uniform in ±path_scale [action units].
    """

    n_coef: int = 12
    restarts: int = 8
    random_scales: tuple[float, ...] = (0.15, 0.3, 0.5)
    coarse_control_dt: float = 0.05
    coarse_evals: int = 50
    keep: int = 2
    fine_evals: int = 12
    error_weight: float = 1e3
    memory: int = 8
    bound: float = 1.0
    seed: int = 0
    path_scale: float = 0.5

    def __post_init__(self) -> None:
        if self.n_coef < 4:
            raise ValueError(f"n_coef must be at least 4 for a cubic B-spline, got {self.n_coef}")
        if self.restarts < 2 or not 1 <= self.keep <= self.restarts:
            raise ValueError(f"need restarts ≥ 2 and 1 ≤ keep ≤ restarts, got {self.restarts}, {self.keep}")
        if self.coarse_evals < 1 or self.fine_evals < 0:
            raise ValueError("coarse_evals must be ≥ 1 and fine_evals ≥ 0")
