"""The paper's control law, once (numba): the reference's v_d, the ν ramp, eq. 22's joint rates and the
computed torque of eqs. 24–29. The MuJoCo env's tick (``envs.kernel.tick``) and the twin's ideal-tracking
step (``envs.kernel.twin``) both call it.

Angles [rad], rates [rad/s], lengths [m], times [s], torques [N·m].
"""

from __future__ import annotations

from envs import compiled

compiled.configure()

from numba import njit  # noqa: E402

from envs.kernel.chain import T_C, T_H, pinv  # noqa: E402


@njit(cache=True, inline="always")
def ramp(previous: float, new: float, frac: float) -> float:
    """ν within an agent step: from the previous action's to this one's, ``frac`` of the way."""
    return previous + (new - previous) * frac


@njit(cache=True, inline="always")
def desired_hand_velocity(k_e: float, sx: float, sy: float, dx: float, dy: float, s: float, ds: float, hx: float,
                          hy: float) -> tuple[float, float]:
    """v_d = ṗ_ref + K_e (p_ref − p) [m/s] on the line p_ref = start + s·delta (start (sx, sy), delta (dx, dy)
    [m]) at the profile's s and ṡ = ``ds`` [1/s], the hand p = (hx, hy) [m]."""
    return dx * ds + k_e * (sx + dx * s - hx), dy * ds + k_e * (sy + dy * s - hy)


@njit(cache=True, inline="always")
def saturate(tau: float, limit: float) -> float:
    """τ [N·m] clipped to [−limit, limit]; exact (every bit of τ, NaN included) where |τ| ≤ limit, so inf changes
    nothing."""
    if tau > limit:
        return limit
    if tau < -limit:
        return -limit
    return tau


@njit(cache=True, inline="always")
def control_law(T, J, vdx: float, vdy: float, n1: float, n2: float, n3: float, qd1: float, qd2: float, qd3: float,
                d1: float, d2: float, d3: float, q1: float, q2: float, q3: float, w1m: float, w2m: float, w3m: float,
                k_p: float, k_v: float, dt: float, lim1: float, lim2: float, lim3: float):
    """One tick of the computed-torque law (§3, eqs. 22–29).

    * w = J*⁺(v_d − J*ν) + ν = J*⁺v_d + (I − J*⁺J*)ν (eqs. 22/27), J*⁺ damped (:func:`pinv`);
    * q̈_d = (w − q̇_d)/Δt, so that q̇_d reaches w at the tick's end;
    * u = q̈_d + K_v (q̇_d − q̇) + K_p (q_d − q) (eqs. 26/29) and τ = H* u + c* (eqs. 24/28);
    * τᵢ saturates at the joint's limit (``torque_limit``): |τᵢ| ≤ limᵢ, the torque the actuator can apply.

    Args:
        T: the terms at the measured (q, q̇) (``T_H``, ``T_C`` read); J: J* [6, row-major], inertial.
        vdx, vdy: v_d [m/s]; n1 … n3: ν [rad/s]; qd*: q_d; d*: q̇_d; q*: the measured q; w*m: the measured q̇.
        k_p, k_v: the joint gains; dt: Δt_c [s]; lim1 … lim3: the joints' torque limits [N·m] (inf: none).

    Returns:
        (w [3], q̈_d [3], τ [3] (saturated), J*⁺ [6], ``pinv``'s gram (ia, ib, ic, μ²), the hand rate's residual
        v_d − J*ν [2], τ before the saturation [3]).
    """
    ex, ey = vdx - (J[0] * n1 + J[1] * n2 + J[2] * n3), vdy - (J[3] * n1 + J[4] * n2 + J[5] * n3)
    P, gram = pinv(J[0], J[1], J[2], J[3], J[4], J[5])
    w1, w2, w3 = P[0] * ex + P[1] * ey + n1, P[2] * ex + P[3] * ey + n2, P[4] * ex + P[5] * ey + n3  # eq. 22
    a1, a2, a3 = (w1 - d1) / dt, (w2 - d2) / dt, (w3 - d3) / dt  # q̈_d
    u1 = a1 + k_v * (d1 - w1m) + k_p * (qd1 - q1)  # eq. 26
    u2 = a2 + k_v * (d2 - w2m) + k_p * (qd2 - q2)
    u3 = a3 + k_v * (d3 - w3m) + k_p * (qd3 - q3)
    H11, H12, H13, H22, H23, H33 = T[T_H], T[T_H + 1], T[T_H + 2], T[T_H + 3], T[T_H + 4], T[T_H + 5]
    tau1 = H11 * u1 + H12 * u2 + H13 * u3 + T[T_C]  # eq. 24: τ = H* u + c*
    tau2 = H12 * u1 + H22 * u2 + H23 * u3 + T[T_C + 1]
    tau3 = H13 * u1 + H23 * u2 + H33 * u3 + T[T_C + 2]
    raw = (tau1, tau2, tau3)
    tau1, tau2, tau3 = saturate(tau1, lim1), saturate(tau2, lim2), saturate(tau3, lim3)
    return (w1, w2, w3), (a1, a2, a3), (tau1, tau2, tau3), P, gram, (ex, ey), raw
