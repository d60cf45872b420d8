"""The ``path`` action modes' correction of the hand's reference (numba): p_ref(t) + δ(t), inside the tube by construction.

The correction has a state z = (z_a, z_c) [unitless], along and across the task's line, that integrates the
agent's path action: ż = path_rate · a, a ramping linearly within the agent step from the previous action
to the new one (as the null speed ν does), held over each control tick. The correction is

    δ(t) = R(t) · (z_a u + z_c n) / √(1 + z_a² + z_c²),

u the line's unit direction, n = (−u_y, u_x) across it, so |δ| < R(t) for every z: no action leaves the
bound. R(t) is ``path_margin`` until the last ``path_settle`` seconds and shrinks to ``path_final`` at
t = T along a minimum-jerk blend, so |δ(T)| < ``path_final`` by construction. Both bounds sit inside the
success rules' (``path_margin`` ≤ ``success_max_error``, ``path_final`` < ``success_final_error``), the rest
left to tracking. The controller tracks p_ref + δ with the reference rate ṗ_ref + δ̇, δ̇ the correction's
mean rate over the tick, (δ(t_{i+1}) − δ(t_i))/Δt_c, so that the reference's position is the integral of
its rate; the success rules and the reward still measure the hand against p_ref itself.

``path_axes`` (the loop's) is 2 in ``path`` mode and 1 in ``path_along`` (z_c stays 0).

Lengths [m], times [s], rates [1/s].
"""

from __future__ import annotations

from envs import compiled

compiled.configure()

import math  # noqa: E402

from numba import njit  # noqa: E402

from envs.kernel.layout import (L_DURATION, L_PATH_AXES, L_PATH_FINAL, L_PATH_MARGIN, L_PATH_RATE,  # noqa: E402
                                L_PATH_SETTLE)
from envs.rules import OBS_SIZE  # noqa: E402


@njit(cache=True, inline="always")
def path_radius(loop, t: float) -> float:
    """R(t) [m]: ``path_margin``, blended to ``path_final`` over the last ``path_settle`` s by s(τ) = 10τ³ − 15τ⁴ + 6τ⁵."""
    margin, final, settle, duration = loop[L_PATH_MARGIN], loop[L_PATH_FINAL], loop[L_PATH_SETTLE], loop[L_DURATION]
    tau = min(max((t - (duration - settle)) / settle, 0.0), 1.0)
    return margin + (final - margin) * tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau)


@njit(cache=True, inline="always")
def path_offset(loop, t: float, za: float, zc: float, ux: float, uy: float):
    """δ(t) [m] of the state (za, zc) on the line of unit direction (ux, uy), and ∂δ/∂z [m]:
    (δx, δy, ∂δx/∂za, ∂δx/∂zc, ∂δy/∂za, ∂δy/∂zc)."""
    R = path_radius(loop, t)
    rho = math.sqrt(1.0 + za * za + zc * zc)
    fa, fc = za / rho, zc / rho
    daa, dac, dcc = (1.0 - fa * fa) / rho, -fa * fc / rho, (1.0 - fc * fc) / rho  # ∂f/∂z = (I − f fᵀ)/ρ
    return (R * (fa * ux - fc * uy), R * (fa * uy + fc * ux), R * (daa * ux - dac * uy), R * (dac * ux - dcc * uy),
            R * (daa * uy + dac * ux), R * (dac * uy + dcc * ux))


@njit(cache=True, inline="always")
def path_rates(loop, prev_a: float, prev_c: float, new_a: float, new_c: float, frac: float) -> tuple[float, float]:
    """ż [1/s] over a tick: ``path_rate`` × the path action ramped ``frac`` of the way from the previous to the new
    (z_c's rate is 0 with one axis)."""
    rate = loop[L_PATH_RATE]
    za = rate * (prev_a + (new_a - prev_a) * frac)
    zc = rate * (prev_c + (new_c - prev_c) * frac) if loop[L_PATH_AXES] > 1.0 else 0.0
    return za, zc


@njit(cache=True, inline="always")
def path_tick(loop, t: float, dt: float, za: float, zc: float, ra: float, rc: float, ux: float, uy: float):
    """One control tick of the correction from t [s] with the state (za, zc) and rates (ra, rc) [1/s]:
    (δ(t) [2, m], δ̇ over the tick [2, m/s], z at t + dt [2], ∂δ/∂z at t and at t + dt [4 each, m], as
    :func:`path_offset`'s last four)."""
    za1, zc1 = za + ra * dt, zc + rc * dt
    d0 = path_offset(loop, t, za, zc, ux, uy)
    d1 = path_offset(loop, t + dt, za1, zc1, ux, uy)
    return ((d0[0], d0[1]), ((d1[0] - d0[0]) / dt, (d1[1] - d0[1]) / dt), (za1, zc1), (d0[2], d0[3], d0[4], d0[5]),
            (d1[2], d1[3], d1[4], d1[5]))


@njit(cache=True, inline="always")
def line_direction(dx: float, dy: float) -> tuple[float, float]:
    """The unit direction of a task's line from its displacement (dx, dy) [m]."""
    length = math.sqrt(dx * dx + dy * dy)
    return dx / length, dy / length


@njit(cache=True)
def write_path_observation(out, za: float, zc: float, pa: float, pc: float) -> None:
    """Write the ``path`` modes' ``envs.rules.PATH_OBSERVATIONS`` after the env's 31 in ``out``: z/√(1 + |z|²)
    (δ/R(t), along and across the line) and the previous path action (pa, pc)."""
    rho = math.sqrt(1.0 + za * za + zc * zc)
    out[OBS_SIZE], out[OBS_SIZE + 1], out[OBS_SIZE + 2], out[OBS_SIZE + 3] = za / rho, zc / rho, pa, pc
