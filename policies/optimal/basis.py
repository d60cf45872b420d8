"""The null-speed profile family: clamped cubic B-splines over the steps of an episode (or of its rest).

A profile's null speed s [rad/s] at agent step k (the speed replayed along the unit null vector
n(q_k) of J*, so that the action is s·n/ν_max) is ``basis[k] · coefficients``; the rows sample the
spline at the end of each agent step, where the env's ν ramp arrives. ``mpc`` re-plans over the
steps left, with a spline whose knots span [t, T] (:func:`horizon_basis`).
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import BSpline

from envs.settings import EnvSettings

DEGREE = 3


def spline_basis(n_coef: int, start: float, stop: float, times: np.ndarray) -> np.ndarray:
    """Clamped cubic B-spline basis [len(times) × n_coef] on [start, stop] (times clipped into it).

    Raises:
        ValueError: for fewer than 4 coefficients (a cubic needs 4) or an empty interval.
    """
    if n_coef < DEGREE + 1:
        raise ValueError(f"a cubic B-spline needs at least {DEGREE + 1} coefficients, got {n_coef}")
    if not stop > start:
        raise ValueError(f"empty spline interval [{start}, {stop}]")
    inner = np.linspace(start, stop, n_coef - DEGREE + 1)
    knots = np.r_[[start] * DEGREE, inner, [stop] * DEGREE]
    return BSpline.design_matrix(np.clip(times, start, stop), knots, DEGREE).toarray()


def agent_step_basis(n_coef: int, settings: EnvSettings) -> np.ndarray:
    """The basis [n_steps × n_coef] on [0, T] at the end of each agent step: the optimum's family."""
    ends = (np.arange(settings.n_steps) + 1) * settings.agent_dt
    return spline_basis(n_coef, 0.0, settings.duration, ends)


def horizon_basis(n_coef: int, settings: EnvSettings, first_step: int) -> np.ndarray:
    """The basis [n_steps × P] of a spline over the steps left, [t_k, T] for k = ``first_step``: rows
    before ``first_step`` are zero (those steps are past), P = min(n_coef, steps left + 3), at least 4
    coefficients while a step remains, so that a short horizon is not over-parametrized."""
    n_steps = settings.n_steps
    left = n_steps - first_step
    basis = np.zeros((n_steps, max(DEGREE + 1, min(n_coef, left + DEGREE))))
    if left <= 0:
        return basis
    ends = (np.arange(first_step, n_steps) + 1) * settings.agent_dt
    basis[first_step:] = spline_basis(basis.shape[1], first_step * settings.agent_dt, settings.duration, ends)
    return basis
