"""The payload estimator's compiled core (numba): its running sums and one tick's momentum equations.

The method (instrumented, weighted least squares on the two linear-momentum rows, shrunk by a prior)
is written out in ``envs.estimator``'s docstring; ``envs.estimator.PayloadEstimator`` is the typed
wrapper, and ``envs.kernel.tick.run_control_step`` feeds it every tick.
"""

from __future__ import annotations

from envs import compiled

compiled.configure()

import math  # noqa: E402

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

from envs import rules  # noqa: E402
from envs.kernel.chain import M_B0, M_C0, MODEL_SIZE  # noqa: E402
from envs.kernel.layout import L_AGENT_DT, L_CONTROL_DT, L_DURATION, L_PATH_AXES  # noqa: E402

#: The estimator's running sums (``envs.estimator``'s docstring: numerator [kg·m²/s²] and denominator [m²/s²],
#: weighted, and Σ w_i ‖z_i‖² for the standard error), the estimate [kg] and the ticks observed.
ESTIMATE_DTYPE = np.dtype([("num", "f8"), ("den", "f8"), ("zz", "f8"), ("estimate", "f8"), ("samples", "i8")])
#: Velocities the estimator measures per tick: base x, y [m/s], attitude and joint rates [rad/s].
N_VELOCITIES = 6
#: v_res [m/s]: the velocity scale below which a tick's weight stops growing (``envs.estimator``'s docstring); a
#: millionth of the hand's typical 0.1–1 m/s, chosen on validation seeds.
VELOCITY_RESOLUTION = 1e-6
#: σ₀ [kg]: the prior's standard deviation on the payload (``envs.estimator``'s docstring), the scale of what the robot
#: is meant to carry; chosen on validation seeds.
PRIOR_STD = 100.0

#: Offset of the total mass [kg] in the chain's constants (the last of ``MODEL_FIELDS``).
M_MASS = MODEL_SIZE - 1


@njit(cache=True)
def rate_directions(m, qpos, out) -> None:
    """D^C_j and D^B_j [m, inertial] into ``out`` [2 × 4 × 2]: how the rate of the attitude (j = 0) and of
    joint j moves the chain's centre of mass (row 0) and its hand (row 1), Σ_{k≥j} C_k u_k^⊥ and
    Σ_{k≥j} B_k u_k^⊥ along the absolute link angles of ``qpos`` [6]."""
    theta = qpos[2]
    angles = np.empty(4)
    for k in range(4):
        angles[k] = theta
        if k < 3:
            theta += qpos[3 + k]
    for row in range(2):
        x = y = 0.0
        for k in range(3, -1, -1):
            length = m[M_C0 + k] if row == 0 else m[M_B0 + k]  # C_k, B_k
            x -= length * math.sin(angles[k])
            y += length * math.cos(angles[k])
            out[row, k, 0], out[row, k, 1] = x, y


@njit(cache=True)
def observe_momentum(nominal, est, qpos, qvel, noise, sigma: float, zx: float, zy: float) -> None:
    """Add one tick's momentum equations to the weighted instrumental least squares ``est`` (an
    :data:`ESTIMATE_DTYPE` array of one) and update its estimate [kg] (``envs.estimator``'s docstring).

    ``nominal`` is the MJCF robot's chain [MODEL_SIZE] (no payload), ``qpos`` [6] and ``qvel`` [6]
    MuJoCo's state, ``noise`` [6] standard normal draws, each velocity measured as qvel_i (1 + σ noise_i),
    and (zx, zy) [m/s] the instrument, the reference hand velocity at the tick.
    """
    w = np.empty(N_VELOCITIES)
    for i in range(N_VELOCITIES):
        w[i] = qvel[i] * (1.0 + sigma * noise[i])
    D = np.empty((2, 4, 2))
    rate_directions(nominal, qpos, D)
    e = est[0]
    mass, m_hat = nominal[M_MASS], e.estimate  # M_r
    base2 = w[0] * w[0] + w[1] * w[1]
    cx, cy, hx, hy = w[0], w[1], w[0], w[1]
    spread = (mass + m_hat) * (mass + m_hat) * base2  # the residual's variance over σ²
    for j in range(4):
        r = w[2 + j]
        cx, cy, hx, hy = cx + r * D[0, j, 0], cy + r * D[0, j, 1], hx + r * D[1, j, 0], hy + r * D[1, j, 1]
        gx, gy = mass * D[0, j, 0] + m_hat * D[1, j, 0], mass * D[0, j, 1] + m_hat * D[1, j, 1]
        spread += r * r * (gx * gx + gy * gy)
    floor = mass * VELOCITY_RESOLUTION
    weight = 1.0 / (sigma * sigma * spread + floor * floor)
    e.num -= weight * mass * (zx * cx + zy * cy)
    e.den += weight * (zx * hx + zy * hy)
    e.zz += weight * (zx * zx + zy * zy)
    e.samples += 1
    if e.den > 0.0:
        s2 = 0.5 * e.zz / (e.den * e.den)  # the ratio's variance
        e.estimate = max(0.0, e.num / e.den * PRIOR_STD * PRIOR_STD / (PRIOR_STD * PRIOR_STD + s2))


@njit(cache=True)
def reference_velocity(loop, ctl, tick: int) -> tuple[float, float]:
    """ṗ_ref [m/s] at the end of tick ``tick`` of the controller's step (``ctl`` a CONTROL_DTYPE array of one), plus
    the last tick's δ̇ in the ``path`` modes (the reference the hand follows)."""
    c = ctl[0]
    _, ds = rules.min_jerk(rules.tick_time(c.step, tick, loop[L_AGENT_DT], loop[L_CONTROL_DT]), loop[L_DURATION])
    if loop[L_PATH_AXES] > 0.0:
        return c.delta[0] * ds + c.path_v[0], c.delta[1] * ds + c.path_v[1]
    return c.delta[0] * ds, c.delta[1] * ds


