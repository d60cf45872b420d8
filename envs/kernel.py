"""The closed loop's one model, compiled (numba): the planar chain, the computed-torque tick, the
twin's ideal-tracking step and their exact derivatives.

Everything that models the robot calls this module: the MuJoCo env's controller
(:func:`control_tick`, MuJoCo integrating the plant), the twin and its vector env
(:func:`twin_step`), the solver and ``mpc`` (:func:`profile_objective`, forward-mode derivatives
with respect to a null-speed profile's coefficients), the observation (:func:`observe`) and the
DME policies (:func:`dme_sensitivity`). Every constant comes from the MJCF (:func:`chain_model`).

**Closed-form planar dynamics.** With zero linear momentum the system's centre of mass c is fixed,
and every point of the robot is c + Σ_k V_k u_k(θ_k), a sum over the four bodies (base, links 1–3)
of constant lengths V_k [m] along the unit vectors u_k of their absolute angles θ = P q̄,
q̄ = (q0, q1, q2, q3), P lower-triangular ones. The kinetic energy is

    T = ½ θ̇ᵀ K(θ) θ̇,   K_kl = D_kl cos(θ_k − θ_l) + I_k δ_kl,   D = Σ_b m_b V_b V_bᵀ,

so M̄ = Pᵀ K P [4×4] is the inertia in q̄. Zero angular momentum gives q̇0 = F q̇ with
F = −M̄_0q / M̄_00 (eq. 16), the reduced inertia is H* = M̄_qq − M̄_0qᵀ M̄_0q / M̄_00 (eq. 1's M), and
(zero-momentum Routh reduction) c* = Ȳᵀ Pᵀ C_θ with Ȳ = [F; I], C_θ,k = Σ_l D_kl sin(θ_k − θ_l) θ̇_l²
(eq. 1's h). The hand's generalized Jacobian is J* = Σ_k W_k u_k^⊥ (P Ȳ)_k (eq. 2).

**Layouts**, each owned here once: the chain's constants (:data:`MODEL_FIELDS`), the loop's
settings (:data:`LOOP_FIELDS`), the terms and their Jacobians (``T_*`` offsets), the twin's state
and task records (:data:`STATE_DTYPE`, :data:`TASK_DTYPE`), the controller's record
(:data:`CONTROL_DTYPE`) and the tangent rows (``D_*``).

Shapes in the docstrings; angles [rad], lengths [m], times [s], torques [N·m].
"""

from __future__ import annotations

from envs import compiled

compiled.configure()
compiled.announce_first_compile()

import math  # noqa: E402

import numpy as np  # noqa: E402
from llvmlite import ir  # noqa: E402
from numba import njit, types  # noqa: E402
from numba.extending import intrinsic  # noqa: E402

from envs import dme, rules  # noqa: E402
from envs.settings import EnvSettings  # noqa: E402

# ------------------------------------------------------------------------------- constants
#: The chain's constants (:func:`chain_model`): D (upper triangle, row-major) [kg·m²], I [kg·m²],
#: W (hand about the system's CoM) [m], B (hand about the base's CoM) [m], C (system CoM about the
#: base's CoM) [m], each along u_0 … u_3, and the total mass [kg].
MODEL_FIELDS = ("D00", "D01", "D02", "D03", "D11", "D12", "D13", "D22", "D23", "D33", "I0", "I1", "I2", "I3",
                "W0", "W1", "W2", "W3", "B0", "B1", "B2", "B3", "C0", "C1", "C2", "C3", "mass")
MODEL_SIZE = len(MODEL_FIELDS)


def chain_model(masses: np.ndarray, inertias: np.ndarray, link_lengths: np.ndarray, com_offsets: np.ndarray,
                mount_offset: float, payload_mass: float = 0.0) -> np.ndarray:
    """The chain's constants [MODEL_SIZE] (:data:`MODEL_FIELDS`) of a planar base + 3-link arm.

    Args:
        masses: [4] kg, base then links 1–3; inertias: [4] kg·m² about each CoM.
        link_lengths: [3] m, joint to joint (link 3: to the hand); com_offsets: [3] m, joint to CoM.
        mount_offset: m, base CoM to joint 1 along the base's x axis.
        payload_mass: kg, a point mass at the hand (no inertia of its own).
    """
    a = float(mount_offset)
    l1, l2, l3 = (float(x) for x in link_lengths)
    c1, c2, c3 = (float(x) for x in com_offsets)
    hand = np.array([a, l1, l2, l3])
    rows = np.array([[0.0, 0.0, 0.0, 0.0], [a, c1, 0.0, 0.0], [a, l1, c2, 0.0], [a, l1, l2, c3], hand])
    m = np.append(np.asarray(masses, dtype=float), float(payload_mass))
    com = m @ rows / m.sum()
    V = rows - com
    D = (V.T * m) @ V
    upper = [D[i, j] for i in range(4) for j in range(i, 4)]
    return np.array([*upper, *np.asarray(inertias, dtype=float), *(hand - com), *hand, *com, m.sum()])


#: The loop's settings (:func:`loop_vector`), float64; counts stored as floats.
LOOP_FIELDS = ("control_dt", "agent_dt", "n_ticks", "n_steps", "duration", "k_e", "k_p", "k_v", "nu_max",
               "divergence_error", "success_final_error", "success_max_error", "smooth_eps", "torque_weight",
               "tracking_weight", "failure_penalty")
#: ε [N·m] of the smooth |τ| ≈ √(τ² + ε²) − ε that the solver and ``mpc`` minimize.
SMOOTH_EPS = 0.05


def loop_vector(settings: EnvSettings, smooth_eps: float = SMOOTH_EPS) -> np.ndarray:
    """The settings the compiled loop reads [len(LOOP_FIELDS)], in :data:`LOOP_FIELDS` order."""
    values = {name: getattr(settings, name) for name in LOOP_FIELDS if hasattr(settings, name)}
    values.update(n_ticks=settings.n_ticks, n_steps=settings.n_steps, smooth_eps=smooth_eps)
    return np.array([float(values[name]) for name in LOOP_FIELDS])


# Offsets into a terms vector (:func:`terms`): J*_b [2×3] row-major (base frame), H* (upper triangle
# 11, 12, 13, 22, 23, 33), F [3], the hand about the system's CoM [2] (base frame), c* [3].
T_J, T_H, T_F, T_HAND, T_C = 0, 6, 12, 15, 17
T_VALUES = 20
#: With the Jacobian: T_VALUES + T_VALUES·j + v holds ∂value_v/∂q_j (c* at fixed rates), and
#: T_DCDW + 3j + i holds ∂c*_i/∂q̇_j.
T_DCDW = T_VALUES * 4
T_SIZE = T_DCDW + 9

# The twin's records.
STATE_DTYPE = np.dtype([("q", "f8", (3,)), ("qd", "f8", (3,)), ("q0", "f8"), ("nu", "f8", (3,)), ("step", "i8"),
                        ("torque", "f8"), ("smooth", "f8"), ("max_error", "f8"), ("error", "f8"), ("alive", "?")])
"""One closed loop at the start of an agent step, under ideal tracking (q = q_d, q̇ = q̇_d): joint
angles q [rad] and rates qd [rad/s], base attitude q0 [rad], the previous action's ν [rad/s], agent
steps taken, ∫Σ|τ|dt and its smooth stand-in so far [N·m·s], the largest and the last hand error [m],
and whether it has not diverged."""
TASK_DTYPE = np.dtype([("q_start", "f8", (3,)), ("start", "f8", (2,)), ("delta", "f8", (2,)),
                       ("com", "f8", (2,))])
"""A task: start joint angles [rad], start hand position and target − start [m], and the system's
centre of mass [m] (fixed: the momentum is zero), inertial frame."""
#: What :func:`twin_step` reports of one agent step: ∫Σ|τ|dt, its smooth stand-in [N·m·s], the
#: largest and the last hand error [m], and the last tick's τ [3, N·m].
S_TORQUE, S_SMOOTH, S_MAX_ERROR, S_ERROR, S_TAU = 0, 1, 2, 3, 4
S_SIZE = 7
# Rows of a tangent workspace [D_SIZE × lanes]: q, q̇ (= q̇_d), q0, the previous ν, the smooth
# torque, the largest and the last hand error.
D_Q, D_QD, D_Q0, D_NU, D_SMOOTH, D_MAX, D_ERR = 0, 3, 6, 7, 10, 11, 12
D_SIZE = 13


# ------------------------------------------------------------------------------- the chain
@njit(cache=True)
def _coriolis(D01, D02, D03, D12, D13, D23, s1, s2, s3, s12, s13, s23, p0, p1, p2, p3):
    """C_θ = (C0 … C3), C_a = Σ_b D_ab sin(θ_a − θ_b) θ̇_b², from sines and squared rates p_b."""
    C0 = -(D01 * s1 * p1 + D02 * s2 * p2 + D03 * s3 * p3)  # sin(θ0 − θb) = −sin θb, θ0 = 0
    C1 = D01 * s1 * p0 + D12 * s12 * p2 + D13 * s13 * p3
    C2 = D02 * s2 * p0 - D12 * s12 * p1 + D23 * s23 * p3
    C3 = D03 * s3 * p0 - D13 * s13 * p1 - D23 * s23 * p2
    return C0, C1, C2, C3


@njit(cache=True)
def terms(m, q1: float, q2: float, q3: float, w1: float, w2: float, w3: float, out, jacobian: bool) -> None:
    """J*_b, H*, F, the hand and c* at joint angles q and rates w (module docstring), into ``out``.

    Base frame (attitude 0); ``out`` [T_VALUES, or T_SIZE with ``jacobian``] at the ``T_*`` offsets.
    With ``jacobian`` also every value's derivative with respect to q (c* at fixed w) and c*'s with
    respect to w: exact, hand-derived along the unit joint directions.
    """
    D00, D01, D02, D03, D11, D12, D13, D22, D23, D33 = m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8], m[9]
    I0, I1, I2, I3, W0, W1, W2, W3 = m[10], m[11], m[12], m[13], m[14], m[15], m[16], m[17]
    t1, t2 = q1, q1 + q2
    t3 = t2 + q3  # absolute link angles in the base frame
    c1, s1, c2, s2, c3, s3 = math.cos(t1), math.sin(t1), math.cos(t2), math.sin(t2), math.cos(t3), math.sin(t3)
    c12, s12 = c1 * c2 + s1 * s2, s1 * c2 - c1 * s2  # cos, sin(θ1 − θ2)
    c13, s13 = c1 * c3 + s1 * s3, s1 * c3 - c1 * s3
    c23, s23 = c2 * c3 + s2 * s3, s2 * c3 - c2 * s3
    # K and M̄ = Pᵀ K P (column sums of K over the bodies below each row)
    K00, K11, K22, K33 = D00 + I0, D11 + I1, D22 + I2, D33 + I3
    K01, K02, K03, K12, K13, K23 = D01 * c1, D02 * c2, D03 * c3, D12 * c12, D13 * c13, D23 * c23
    T3, T2, T1 = K13 + K23 + K33, K12 + K22 + K23, K11 + K12 + K13
    S3, S2, S1, S0 = K03 + T3, K02 + T2, K01 + T1, K00 + K01 + K02 + K03
    M00, M01, M02, M03 = S0 + S1 + S2 + S3, S1 + S2 + S3, S2 + S3, S3
    M11, M12, M13, M22, M23, M33 = T1 + T2 + T3, T2 + T3, T3, K22 + 2.0 * K23 + K33, K23 + K33, K33
    g1, g2, g3 = M01 / M00, M02 / M00, M03 / M00
    F1, F2, F3 = -g1, -g2, -g3  # eq. 16: q̇0 = F q̇ keeps the angular momentum zero
    out[T_H] = M11 - M01 * g1  # H* = M̄_qq − M̄_0qᵀM̄_0q / M̄_00
    out[T_H + 1] = M12 - M01 * g2
    out[T_H + 2] = M13 - M01 * g3
    out[T_H + 3] = M22 - M02 * g2
    out[T_H + 4] = M23 - M02 * g3
    out[T_H + 5] = M33 - M03 * g3
    out[T_F], out[T_F + 1], out[T_F + 2] = F1, F2, F3
    # the hand W_k u_k and J* = Σ_k W_k u_k^⊥ (P Ȳ)_k: θ̇_k per q̇_j is F_j + [k ≥ j]
    a1, a2, a3 = W1 * s1, W2 * s2, W3 * s3
    b1, b2, b3 = W1 * c1, W2 * c2, W3 * c3
    hx, hy = W0 + b1 + b2 + b3, a1 + a2 + a3
    Ax0, Ax2, Ax3 = -hy, -(a2 + a3), -a3
    Ay0, Ay1, Ay2, Ay3 = hx, b1 + b2 + b3, b2 + b3, b3
    out[T_HAND], out[T_HAND + 1] = hx, hy
    out[T_J], out[T_J + 1], out[T_J + 2] = Ax0 * (F1 + 1.0), Ax0 * F2 + Ax2, Ax0 * F3 + Ax3  # eq. 2
    out[T_J + 3], out[T_J + 4], out[T_J + 5] = Ay0 * F1 + Ay1, Ay0 * F2 + Ay2, Ay0 * F3 + Ay3
    # c* = Ȳᵀ Pᵀ C_θ at absolute rates θ̇ (eq. 1's h)
    r0 = F1 * w1 + F2 * w2 + F3 * w3
    r1 = r0 + w1
    r2 = r1 + w2
    r3 = r2 + w3
    p0, p1, p2, p3 = r0 * r0, r1 * r1, r2 * r2, r3 * r3
    C0, C1, C2, C3 = _coriolis(D01, D02, D03, D12, D13, D23, s1, s2, s3, s12, s13, s23, p0, p1, p2, p3)
    Cs0, Cs1, Cs2, Cs3 = C0 + C1 + C2 + C3, C1 + C2 + C3, C2 + C3, C3
    out[T_C], out[T_C + 1], out[T_C + 2] = Cs0 * F1 + Cs1, Cs0 * F2 + Cs2, Cs0 * F3 + Cs3
    if not jacobian:
        return
    for j in range(3):  # q_j moves θ_k for k ≥ j + 1
        e1, e2 = (1.0 if j == 0 else 0.0), (1.0 if j <= 1 else 0.0)
        dK01, dK02, dK03 = -D01 * s1 * e1, -D02 * s2 * e2, -D03 * s3
        dK12, dK13, dK23 = -D12 * s12 * (e1 - e2), -D13 * s13 * (e1 - 1.0), -D23 * s23 * (e2 - 1.0)
        dT3, dT2, dT1 = dK13 + dK23, dK12 + dK23, dK12 + dK13
        dS3, dS2, dS1, dS0 = dK03 + dT3, dK02 + dT2, dK01 + dT1, dK01 + dK02 + dK03
        dM00, dM01, dM02, dM03 = dS0 + dS1 + dS2 + dS3, dS1 + dS2 + dS3, dS2 + dS3, dS3
        dM11, dM12, dM13, dM22, dM23 = dT1 + dT2 + dT3, dT2 + dT3, dT3, 2.0 * dK23, dK23
        dg1, dg2, dg3 = (dM01 - g1 * dM00) / M00, (dM02 - g2 * dM00) / M00, (dM03 - g3 * dM00) / M00
        dF1, dF2, dF3 = -dg1, -dg2, -dg3
        base = T_VALUES * (j + 1)
        out[base + T_H] = dM11 - dM01 * g1 - M01 * dg1
        out[base + T_H + 1] = dM12 - dM01 * g2 - M01 * dg2
        out[base + T_H + 2] = dM13 - dM01 * g3 - M01 * dg3
        out[base + T_H + 3] = dM22 - dM02 * g2 - M02 * dg2
        out[base + T_H + 4] = dM23 - dM02 * g3 - M02 * dg3
        out[base + T_H + 5] = -dM03 * g3 - M03 * dg3
        out[base + T_F], out[base + T_F + 1], out[base + T_F + 2] = dF1, dF2, dF3
        da1, da2, da3 = b1 * e1, b2 * e2, b3  # d(W_k sin θ_k) = W_k cos θ_k dθ_k
        db1, db2, db3 = -a1 * e1, -a2 * e2, -a3
        dhx, dhy = db1 + db2 + db3, da1 + da2 + da3
        dAx0, dAx2, dAx3 = -dhy, -(da2 + da3), -da3
        dAy0, dAy2, dAy3 = dhx, db2 + db3, db3
        out[base + T_HAND], out[base + T_HAND + 1] = dhx, dhy
        out[base + T_J] = dAx0 * (F1 + 1.0) + Ax0 * dF1
        out[base + T_J + 1] = dAx0 * F2 + Ax0 * dF2 + dAx2
        out[base + T_J + 2] = dAx0 * F3 + Ax0 * dF3 + dAx3
        out[base + T_J + 3] = dAy0 * F1 + Ay0 * dF1 + dAy0
        out[base + T_J + 4] = dAy0 * F2 + Ay0 * dF2 + dAy2
        out[base + T_J + 5] = dAy0 * F3 + Ay0 * dF3 + dAy3
        # c* along q_j at fixed w: the sines and, through F, the base rate move
        ds1, ds2, ds3 = c1 * e1, c2 * e2, c3
        ds12, ds13, ds23 = c12 * (e1 - e2), c13 * (e1 - 1.0), c23 * (e2 - 1.0)
        dr0 = dF1 * w1 + dF2 * w2 + dF3 * w3
        dp0, dp1, dp2, dp3 = 2.0 * r0 * dr0, 2.0 * r1 * dr0, 2.0 * r2 * dr0, 2.0 * r3 * dr0
        X0, X1, X2, X3 = _coriolis(D01, D02, D03, D12, D13, D23, ds1, ds2, ds3, ds12, ds13, ds23, p0, p1, p2, p3)
        Y0, Y1, Y2, Y3 = _coriolis(D01, D02, D03, D12, D13, D23, s1, s2, s3, s12, s13, s23, dp0, dp1, dp2, dp3)
        dC0, dC1, dC2, dC3 = X0 + Y0, X1 + Y1, X2 + Y2, X3 + Y3
        dCs0, dCs1, dCs2, dCs3 = dC0 + dC1 + dC2 + dC3, dC1 + dC2 + dC3, dC2 + dC3, dC3
        out[base + T_C] = dCs0 * F1 + Cs0 * dF1 + dCs1
        out[base + T_C + 1] = dCs0 * F2 + Cs0 * dF2 + dCs2
        out[base + T_C + 2] = dCs0 * F3 + Cs0 * dF3 + dCs3
        # c* along w_j: θ̇_k moves by F_j + [k ≥ j + 1]
        Fj = F1 if j == 0 else (F2 if j == 1 else F3)
        dp0, dp1 = 2.0 * r0 * Fj, 2.0 * r1 * (Fj + e1)
        dp2, dp3 = 2.0 * r2 * (Fj + e2), 2.0 * r3 * (Fj + 1.0)
        Y0, Y1, Y2, Y3 = _coriolis(D01, D02, D03, D12, D13, D23, s1, s2, s3, s12, s13, s23, dp0, dp1, dp2, dp3)
        dCs0, dCs1, dCs2, dCs3 = Y0 + Y1 + Y2 + Y3, Y1 + Y2 + Y3, Y2 + Y3, Y3
        out[T_DCDW + 3 * j] = dCs0 * F1 + dCs1
        out[T_DCDW + 3 * j + 1] = dCs0 * F2 + dCs2
        out[T_DCDW + 3 * j + 2] = dCs0 * F3 + dCs3


#: Offsets in the chain's constants of B (hand about the base's CoM) and C (system CoM about it).
_B0, _C0 = MODEL_FIELDS.index("B0"), MODEL_FIELDS.index("C0")


@njit(cache=True)
def _from_base(m, first: int, x: float, y: float, q0: float, q1: float, q2: float, q3: float) -> tuple[float, float]:
    """(x, y) + Σ_k m[first + k] u_k, the unit vectors u_k of the bodies' absolute angles: a point of
    the chain [m], inertial frame, from the base's CoM (x, y), its attitude q0 and the joints."""
    t1 = q0 + q1
    t2 = t1 + q2
    t3 = t2 + q3
    L0, L1, L2, L3 = m[first], m[first + 1], m[first + 2], m[first + 3]
    return (x + L0 * math.cos(q0) + L1 * math.cos(t1) + L2 * math.cos(t2) + L3 * math.cos(t3),
            y + L0 * math.sin(q0) + L1 * math.sin(t1) + L2 * math.sin(t2) + L3 * math.sin(t3))


@njit(cache=True)
def hand_from_base(m, x: float, y: float, q0: float, q1: float, q2: float, q3: float) -> tuple[float, float]:
    """The hand [m], inertial frame, from the base's CoM (x, y) [m], its attitude q0 and the joints."""
    return _from_base(m, _B0, x, y, q0, q1, q2, q3)


@njit(cache=True)
def com_from_base(m, x: float, y: float, q0: float, q1: float, q2: float, q3: float) -> tuple[float, float]:
    """The system's centre of mass [m], inertial frame (as :func:`hand_from_base`, lengths C)."""
    return _from_base(m, _C0, x, y, q0, q1, q2, q3)


@njit(cache=True)
def rotated_jacobian(T, cos0: float, sin0: float):
    """J* [6, row-major] in the inertial frame, R(q0) J*_b, from a terms vector."""
    return (cos0 * T[T_J] - sin0 * T[T_J + 3], cos0 * T[T_J + 1] - sin0 * T[T_J + 4],
            cos0 * T[T_J + 2] - sin0 * T[T_J + 5], sin0 * T[T_J] + cos0 * T[T_J + 3],
            sin0 * T[T_J + 1] + cos0 * T[T_J + 4], sin0 * T[T_J + 2] + cos0 * T[T_J + 5])


@njit(cache=True)
def pinv(jx1: float, jx2: float, jx3: float, jy1: float, jy2: float, jy3: float):
    """J*⁺ [3×2, row-major 6] = J*ᵀ(J*J*ᵀ + μ²I)⁻¹ (``rules.damped_gram_inverse``), and (ia, ib, ic, μ²)."""
    a = jx1 * jx1 + jx2 * jx2 + jx3 * jx3
    b = jx1 * jy1 + jx2 * jy2 + jx3 * jy3
    c = jy1 * jy1 + jy2 * jy2 + jy3 * jy3
    ia, ib, ic, mu2 = rules.damped_gram_inverse(a, b, c)
    return ((jx1 * ia + jy1 * ib, jx1 * ib + jy1 * ic, jx2 * ia + jy2 * ib, jx2 * ib + jy2 * ic,
             jx3 * ia + jy3 * ib, jx3 * ib + jy3 * ic), (ia, ib, ic, mu2))


@njit(cache=True)
def pinv_tangent(J, dJ, gram) -> tuple:
    """dJ*⁺ [6] for a change dJ [6] of J [6] (row-major), with ``gram`` = (ia, ib, ic, μ²) of :func:`pinv`.

    J*⁺ = J*ᵀA⁻¹, A = J*J*ᵀ + μ²I: dJ*⁺ = dJᵀA⁻¹ − J*ᵀA⁻¹ dA A⁻¹, dA = dJ J*ᵀ + J* dJᵀ + dμ² I
    (dμ² from the damping's dependence on σ_min, inside its region only).
    """
    jx1, jx2, jx3, jy1, jy2, jy3 = J
    ex1, ex2, ex3, ey1, ey2, ey3 = dJ
    ia, ib, ic, mu2 = gram
    a = jx1 * jx1 + jx2 * jx2 + jx3 * jx3
    b = jx1 * jy1 + jx2 * jy2 + jx3 * jy3
    c = jy1 * jy1 + jy2 * jy2 + jy3 * jy3
    da = 2.0 * (jx1 * ex1 + jx2 * ex2 + jx3 * ex3)
    db = ex1 * jy1 + ex2 * jy2 + ex3 * jy3 + jx1 * ey1 + jx2 * ey2 + jx3 * ey3
    dc = 2.0 * (jy1 * ey1 + jy2 * ey2 + jy3 * ey3)
    dmu2 = 0.0
    if mu2 > 0.0:
        det0 = a * c - b * b
        root = math.sqrt(0.25 * (a - c) * (a - c) + b * b)
        top = 0.5 * (a + c) + root
        sigma2 = det0 / top
        if sigma2 > 0.0:
            dtop = 0.5 * (da + dc) + (0.25 * (a - c) * (da - dc) + b * db) / root
            dsigma2 = (da * c + a * dc - 2.0 * b * db - sigma2 * dtop) / top
            dmu2 = -dsigma2 / (rules.SINGULAR_SIGMA ** 2) * rules.SINGULAR_DAMPING ** 2
    ap, cp = a + mu2, c + mu2
    dap, dcp = da + dmu2, dc + dmu2
    det = ap * cp - b * b
    ddet = dap * cp + ap * dcp - 2.0 * b * db
    dia, dib, dic = (dcp - ia * ddet) / det, (-db - ib * ddet) / det, (dap - ic * ddet) / det
    return (ex1 * ia + jx1 * dia + ey1 * ib + jy1 * dib, ex1 * ib + jx1 * dib + ey1 * ic + jy1 * dic,
            ex2 * ia + jx2 * dia + ey2 * ib + jy2 * dib, ex2 * ib + jx2 * dib + ey2 * ic + jy2 * dic,
            ex3 * ia + jx3 * dia + ey3 * ib + jy3 * dib, ex3 * ib + jx3 * dib + ey3 * ic + jy3 * dic)


@njit(cache=True)
def null_vector(T) -> tuple[float, float, float, float]:
    """(n1, n2, n3, |row₁ × row₂|): the unit null vector of J*, n ∝ row₁ × row₂ (frame-invariant)."""
    jx1, jx2, jx3, jy1, jy2, jy3 = T[T_J], T[T_J + 1], T[T_J + 2], T[T_J + 3], T[T_J + 4], T[T_J + 5]
    n1, n2, n3 = jx2 * jy3 - jx3 * jy2, jx3 * jy1 - jx1 * jy3, jx1 * jy2 - jx2 * jy1
    norm = max(math.sqrt(n1 * n1 + n2 * n2 + n3 * n3), 1e-12)
    return n1 / norm, n2 / norm, n3 / norm, norm


@njit(cache=True)
def null_vector_tangent(T, n1, n2, n3, norm, dJ) -> tuple[float, float, float]:
    """dn [3] for a change dJ [6] of J*_b (``T``'s), n and |row₁ × row₂| from :func:`null_vector`."""
    jx1, jx2, jx3, jy1, jy2, jy3 = T[T_J], T[T_J + 1], T[T_J + 2], T[T_J + 3], T[T_J + 4], T[T_J + 5]
    ex1, ex2, ex3, ey1, ey2, ey3 = dJ
    d1 = ex2 * jy3 - ex3 * jy2 + jx2 * ey3 - jx3 * ey2
    d2 = ex3 * jy1 - ex1 * jy3 + jx3 * ey1 - jx1 * ey3
    d3 = ex1 * jy2 - ex2 * jy1 + jx1 * ey2 - jx2 * ey1
    along = n1 * d1 + n2 * d2 + n3 * d3
    return (d1 - n1 * along) / norm, (d2 - n2 * along) / norm, (d3 - n3 * along) / norm


@njit(cache=True)
def _column(T, j: int, v: int) -> float:
    """∂(terms value v)/∂q_j."""
    return T[T_VALUES * (j + 1) + v]


@njit(cache=True)
def _along(T, v: int, d1: float, d2: float, d3: float) -> float:
    """Change of terms value v along the joint motion (d1, d2, d3)."""
    return _column(T, 0, v) * d1 + _column(T, 1, v) * d2 + _column(T, 2, v) * d3


# ---------------------------------------------------------------------- the MuJoCo controller
CONTROL_DTYPE = np.dtype([("q_d", "f8", (3,)), ("qdot_d", "f8", (3,)), ("nu_prev", "f8", (3,)),
                          ("nu_new", "f8", (3,)), ("start", "f8", (2,)), ("delta", "f8", (2,)), ("step", "i8"),
                          ("warnings", "i8"), ("torque", "f8"), ("torque_l2", "f8"), ("max_error", "f8"),
                          ("error", "f8")])
"""The MuJoCo env's controller between ticks: the desired joint angles [rad] and rates [rad/s], the ν
[rad/s] the step ramps from and to, the task's line (start, target − start) [m], the agent step,
MuJoCo's warning count at the step's start, and the step's ∫Σ|τ|dt, ∫‖τ‖dt [N·m·s], largest and last
hand error [m]."""


@njit(cache=True)
def begin_control_step(ctl, step: int, nu, warnings) -> None:
    """Start an agent step of the controller ``ctl`` (a :data:`CONTROL_DTYPE` array of one): ν ramps
    from the last action's to ``nu`` [3, rad/s]; MuJoCo's warning count and the step's sums restart."""
    c = ctl[0]
    for i in range(3):
        c.nu_prev[i] = c.nu_new[i]
        c.nu_new[i] = nu[i]
    c.step = step
    total = 0
    for i in range(warnings.shape[0]):
        total += warnings[i]
    c.warnings = total
    c.torque = c.torque_l2 = c.max_error = 0.0


@njit(cache=True)
def control_tick(m, loop, ctl, tick: int, qpos, qvel, ctrl, force, warnings, T) -> bool:
    """One pass of the paper's computed-torque loop (§3, eqs. 22–29) on the MuJoCo state; False if diverged.

    ``tick`` 1 … n_ticks first accounts for the tick MuJoCo just integrated: the torque it applied
    (``force`` [3], ``data.actuator_force``), a finite state and no new MuJoCo warning, and the hand
    error at the tick's end. ``tick`` 0 … n_ticks − 1 then sets ``ctrl`` [3] for the next tick:

    * v_d = ṗ_ref + K_e (p_ref − p), the hand p from the measured ``qpos`` [6];
    * w = J*⁺(v_d − J*ν) + ν = J*⁺v_d + (I − J*⁺J*)ν (eqs. 22/27), ν ramping to the step's action;
    * q̈_d = (w − q̇_d)/Δt, so that q̇_d reaches w at the tick's end, and q_d its exact integral;
    * u = q̈_d + K_v (q̇_d − q̇) + K_p (q_d − q) (eqs. 26/29) and τ = H* u + c* (eqs. 24/28), with
      J*, H*, c* of the controller's model ``m`` at the measured q, q̇ (``qvel`` [6]).

    ``T`` [T_VALUES] is scratch for the terms.
    """
    dt, agent_dt, n_ticks, duration = loop[0], loop[1], int(loop[2]), loop[4]
    k_e, k_p, k_v = loop[5], loop[6], loop[7]
    c = ctl[0]
    q0, q1, q2, q3 = qpos[2], qpos[3], qpos[4], qpos[5]
    hx, hy = hand_from_base(m, qpos[0], qpos[1], q0, q1, q2, q3)
    s, ds = rules.min_jerk(rules.tick_time(c.step, tick, agent_dt, dt), duration)
    rx, ry = c.start[0] + c.delta[0] * s, c.start[1] + c.delta[1] * s
    if tick > 0:  # the tick MuJoCo just integrated: τ was held over it
        f1, f2, f3 = force[0], force[1], force[2]
        c.torque += (abs(f1) + abs(f2) + abs(f3)) * dt
        c.torque_l2 += math.sqrt(f1 * f1 + f2 * f2 + f3 * f3) * dt
        total = 0.0
        for i in range(qpos.shape[0]):
            total += qpos[i]
        for i in range(qvel.shape[0]):
            total += qvel[i]
        new_warnings = 0
        for i in range(warnings.shape[0]):
            new_warnings += warnings[i]
        # MuJoCo answers a NaN/inf/huge state with a warning and a reset to qpos0: both end the episode
        if not math.isfinite(total) or new_warnings != c.warnings:
            return False
        error = math.hypot(rx - hx, ry - hy)
        c.error = error
        c.max_error = max(c.max_error, error)
        if rules.is_diverged(error, loop[9]):
            return False
    if tick >= n_ticks:
        return True
    terms(m, q1, q2, q3, qvel[3], qvel[4], qvel[5], T, False)
    cos0, sin0 = math.cos(q0), math.sin(q0)
    J = rotated_jacobian(T, cos0, sin0)
    vdx, vdy = c.delta[0] * ds + k_e * (rx - hx), c.delta[1] * ds + k_e * (ry - hy)  # v_d
    frac = (tick + 1.0) / n_ticks  # ν ramps from the previous action's to this one's
    n1 = c.nu_prev[0] + (c.nu_new[0] - c.nu_prev[0]) * frac
    n2 = c.nu_prev[1] + (c.nu_new[1] - c.nu_prev[1]) * frac
    n3 = c.nu_prev[2] + (c.nu_new[2] - c.nu_prev[2]) * frac
    ex, ey = vdx - (J[0] * n1 + J[1] * n2 + J[2] * n3), vdy - (J[3] * n1 + J[4] * n2 + J[5] * n3)
    P, _ = pinv(J[0], J[1], J[2], J[3], J[4], J[5])
    w1, w2, w3 = P[0] * ex + P[1] * ey + n1, P[2] * ex + P[3] * ey + n2, P[4] * ex + P[5] * ey + n3  # eq. 22
    d1, d2, d3 = c.qdot_d[0], c.qdot_d[1], c.qdot_d[2]
    a1, a2, a3 = (w1 - d1) / dt, (w2 - d2) / dt, (w3 - d3) / dt  # q̈_d
    u1 = a1 + k_v * (d1 - qvel[3]) + k_p * (c.q_d[0] - q1)  # eq. 26
    u2 = a2 + k_v * (d2 - qvel[4]) + k_p * (c.q_d[1] - q2)
    u3 = a3 + k_v * (d3 - qvel[5]) + k_p * (c.q_d[2] - q3)
    H11, H12, H13, H22, H23, H33 = T[T_H], T[T_H + 1], T[T_H + 2], T[T_H + 3], T[T_H + 4], T[T_H + 5]
    ctrl[0] = H11 * u1 + H12 * u2 + H13 * u3 + T[T_C]  # eq. 24: τ = H* u + c*
    ctrl[1] = H12 * u1 + H22 * u2 + H23 * u3 + T[T_C + 1]
    ctrl[2] = H13 * u1 + H23 * u2 + H33 * u3 + T[T_C + 2]
    half = 0.5 * dt * dt
    c.q_d[0] += d1 * dt + a1 * half  # the exact integral of the linear q̇_d
    c.q_d[1] += d2 * dt + a2 * half
    c.q_d[2] += d3 * dt + a3 * half
    c.qdot_d[0], c.qdot_d[1], c.qdot_d[2] = w1, w2, w3
    return True


@intrinsic
def _call_mj_step(typingctx, function, model, data):
    """Call ``void mj_step(const mjModel*, mjData*)`` at the address ``function`` on the model and data at
    the addresses ``model``, ``data`` (MuJoCo's own C function; runtime addresses, so the code caches)."""
    sig = types.void(types.intp, types.intp, types.intp)

    def codegen(context, builder, signature, args):
        fn_addr, model_addr, data_addr = args
        ptr = ir.IntType(8).as_pointer()
        fn = builder.inttoptr(fn_addr, ir.FunctionType(ir.VoidType(), [ptr, ptr]).as_pointer())
        builder.call(fn, [builder.inttoptr(model_addr, ptr), builder.inttoptr(data_addr, ptr)])
        return context.get_dummy_value()

    return sig, codegen


@njit(cache=True)
def run_control_step(m, loop, ctl, qpos, qvel, ctrl, force, warnings, T, mj_step, model, data, n_substeps: int,
                     step: int, nu) -> bool:
    """One agent step of :func:`control_tick` and MuJoCo's ``mj_step`` (``n_substeps`` per tick), in one call.

    ``mj_step``, ``model``, ``data`` are the addresses of MuJoCo's ``mj_step`` and of the ``mjModel`` and
    ``mjData`` that ``qpos`` … ``warnings`` view; the same as ``envs.controller``'s Python loop of
    ``control_tick`` and ``mujoco.mj_step``, without a Python call per tick. False if diverged.
    """
    begin_control_step(ctl, step, nu, warnings)
    n_ticks = int(loop[2])
    for i in range(n_ticks + 1):
        if not control_tick(m, loop, ctl, i, qpos, qvel, ctrl, force, warnings, T):
            return False
        if i < n_ticks:
            for _ in range(n_substeps):
                _call_mj_step(mj_step, model, data)
    return True


# ------------------------------------------------------------------------------- the twin
@njit(cache=True)
def twin_step(m, loop, task, st, nu_new, T0, T1, out, tan, dnu_new, lanes: int) -> None:
    """One agent step of the twin's closed loop for one row (ideal tracking), in place.

    The env's tick (:func:`control_tick`) with the joints on q_d: q = q_d, q̇ = q̇_d, so u = q̈_d and
    τ = H* q̈_d + c* (eq. 24), and the base attitude follows momentum, q̇0 = F q̇ (eq. 16, trapezoidal
    over the tick). Everything else is the env's: the ν ramp, v_d, the damped J*⁺ of eq. 22, the
    exact integral of q̇_d, the divergence rule. A diverged row keeps its last finite state.

    Args:
        m, loop: the chain's constants and the loop's settings.
        task: a :data:`TASK_DTYPE` record; st: a :data:`STATE_DTYPE` record, advanced in place.
        nu_new: [3] this step's ν [rad/s] (the env action × ν_max, clipped).
        T0: [T_SIZE] the terms at the row's (q, q̇), with their Jacobian when ``lanes`` > 0; on
            return, the terms at the new state. T1: [T_SIZE] scratch.
        out: [S_SIZE] what the step did (``S_*``).
        tan, dnu_new, lanes: forward-mode tangents: ``tan`` [D_SIZE × P] (``D_*`` rows) of the state,
            advanced in place, and ``dnu_new`` [3 × P] of ``nu_new``; the first ``lanes`` of them are
            propagated (the others stay as they are: zero, for directions that have not yet acted). With
            P > 0 the terms carry their Jacobian.
    """
    dt, agent_dt, n_ticks, n_steps, duration = loop[0], loop[1], int(loop[2]), int(loop[3]), loop[4]
    k_e, div, eps = loop[5], loop[9], loop[12]
    out[S_TORQUE] = out[S_SMOOTH] = out[S_MAX_ERROR] = 0.0
    out[S_ERROR] = st.error
    if not st.alive or st.step >= n_steps:
        return
    k = st.step
    sx, sy, dx, dy, cx, cy = task.start[0], task.start[1], task.delta[0], task.delta[1], task.com[0], task.com[1]
    q1, q2, q3, d1, d2, d3, q0 = st.q[0], st.q[1], st.q[2], st.qd[0], st.qd[1], st.qd[2], st.q0
    p1, p2, p3, e1, e2, e3 = st.nu[0], st.nu[1], st.nu[2], nu_new[0], nu_new[1], nu_new[2]
    jac = tan.shape[1] > 0
    half = 0.5 * dt * dt
    torque = smooth = step_max = 0.0
    max_error = st.max_error
    error = st.error
    alive = True
    tau1 = tau2 = tau3 = 0.0
    for i in range(n_ticks):
        frac = (i + 1.0) / n_ticks
        n1, n2, n3 = p1 + (e1 - p1) * frac, p2 + (e2 - p2) * frac, p3 + (e3 - p3) * frac
        s, ds = rules.min_jerk(rules.tick_time(k, i, agent_dt, dt), duration)
        s_end, _ = rules.min_jerk(rules.tick_time(k, i + 1, agent_dt, dt), duration)
        cos0, sin0 = math.cos(q0), math.sin(q0)
        J = rotated_jacobian(T0, cos0, sin0)
        hbx, hby = T0[T_HAND], T0[T_HAND + 1]
        hx, hy = cx + cos0 * hbx - sin0 * hby, cy + sin0 * hbx + cos0 * hby
        vdx, vdy = dx * ds + k_e * (sx + dx * s - hx), dy * ds + k_e * (sy + dy * s - hy)  # v_d
        ex, ey = vdx - (J[0] * n1 + J[1] * n2 + J[2] * n3), vdy - (J[3] * n1 + J[4] * n2 + J[5] * n3)
        P, gram = pinv(J[0], J[1], J[2], J[3], J[4], J[5])
        w1, w2, w3 = P[0] * ex + P[1] * ey + n1, P[2] * ex + P[3] * ey + n2, P[4] * ex + P[5] * ey + n3  # eq. 22
        a1, a2, a3 = (w1 - d1) / dt, (w2 - d2) / dt, (w3 - d3) / dt  # q̈_d
        H11, H12, H13, H22, H23, H33 = T0[T_H], T0[T_H + 1], T0[T_H + 2], T0[T_H + 3], T0[T_H + 4], T0[T_H + 5]
        tau1 = H11 * a1 + H12 * a2 + H13 * a3 + T0[T_C]  # eq. 24 with u = q̈_d
        tau2 = H12 * a1 + H22 * a2 + H23 * a3 + T0[T_C + 1]
        tau3 = H13 * a1 + H23 * a2 + H33 * a3 + T0[T_C + 2]
        torque += (abs(tau1) + abs(tau2) + abs(tau3)) * dt
        r1, r2, r3 = math.sqrt(tau1 * tau1 + eps * eps), math.sqrt(tau2 * tau2 + eps * eps), math.sqrt(
            tau3 * tau3 + eps * eps)
        smooth += (r1 + r2 + r3 - 3.0 * eps) * dt
        u1, u2, u3 = q1 + d1 * dt + a1 * half, q2 + d2 * dt + a2 * half, q3 + d3 * dt + a3 * half
        terms(m, u1, u2, u3, w1, w2, w3, T1, jac)
        F1, F2, F3, G1, G2, G3 = T0[T_F], T0[T_F + 1], T0[T_F + 2], T1[T_F], T1[T_F + 1], T1[T_F + 2]
        v0 = q0 + 0.5 * dt * (F1 * d1 + F2 * d2 + F3 * d3 + G1 * w1 + G2 * w2 + G3 * w3)  # eq. 16, trapezoid
        cos1, sin1 = math.cos(v0), math.sin(v0)
        gbx, gby = T1[T_HAND], T1[T_HAND + 1]
        gx, gy = cx + cos1 * gbx - sin1 * gby, cy + sin1 * gbx + cos1 * gby
        fx, fy = sx + dx * s_end - gx, sy + dy * s_end - gy
        err = math.sqrt(fx * fx + fy * fy)
        if lanes > 0:  # forward-mode tangents of this tick, one lane per direction
            for l in range(lanes):
                dq1, dq2, dq3 = tan[D_Q, l], tan[D_Q + 1, l], tan[D_Q + 2, l]
                dd1, dd2, dd3 = tan[D_QD, l], tan[D_QD + 1, l], tan[D_QD + 2, l]
                dq0 = tan[D_Q0, l]
                dn1 = tan[D_NU, l] + (dnu_new[0, l] - tan[D_NU, l]) * frac
                dn2 = tan[D_NU + 1, l] + (dnu_new[1, l] - tan[D_NU + 1, l]) * frac
                dn3 = tan[D_NU + 2, l] + (dnu_new[2, l] - tan[D_NU + 2, l]) * frac
                # terms at the tick's start along (dq, dq̇)
                b = (_along(T0, T_J, dq1, dq2, dq3), _along(T0, T_J + 1, dq1, dq2, dq3),
                     _along(T0, T_J + 2, dq1, dq2, dq3), _along(T0, T_J + 3, dq1, dq2, dq3),
                     _along(T0, T_J + 4, dq1, dq2, dq3), _along(T0, T_J + 5, dq1, dq2, dq3))
                # R(q0) turns with q0: ∂(R J_b)/∂q0 = (−J_y, J_x)
                dJ = (cos0 * b[0] - sin0 * b[3] - J[3] * dq0, cos0 * b[1] - sin0 * b[4] - J[4] * dq0,
                      cos0 * b[2] - sin0 * b[5] - J[5] * dq0, sin0 * b[0] + cos0 * b[3] + J[0] * dq0,
                      sin0 * b[1] + cos0 * b[4] + J[1] * dq0, sin0 * b[2] + cos0 * b[5] + J[2] * dq0)
                dhbx, dhby = _along(T0, T_HAND, dq1, dq2, dq3), _along(T0, T_HAND + 1, dq1, dq2, dq3)
                dhx = cos0 * dhbx - sin0 * dhby - (hy - cy) * dq0
                dhy = sin0 * dhbx + cos0 * dhby + (hx - cx) * dq0
                dex = -k_e * dhx - (dJ[0] * n1 + dJ[1] * n2 + dJ[2] * n3 + J[0] * dn1 + J[1] * dn2 + J[2] * dn3)
                dey = -k_e * dhy - (dJ[3] * n1 + dJ[4] * n2 + dJ[5] * n3 + J[3] * dn1 + J[4] * dn2 + J[5] * dn3)
                dP = pinv_tangent(J, dJ, gram)
                dw1 = dP[0] * ex + P[0] * dex + dP[1] * ey + P[1] * dey + dn1
                dw2 = dP[2] * ex + P[2] * dex + dP[3] * ey + P[3] * dey + dn2
                dw3 = dP[4] * ex + P[4] * dex + dP[5] * ey + P[5] * dey + dn3
                da1, da2, da3 = (dw1 - dd1) / dt, (dw2 - dd2) / dt, (dw3 - dd3) / dt
                dH = (_along(T0, T_H, dq1, dq2, dq3), _along(T0, T_H + 1, dq1, dq2, dq3),
                      _along(T0, T_H + 2, dq1, dq2, dq3), _along(T0, T_H + 3, dq1, dq2, dq3),
                      _along(T0, T_H + 4, dq1, dq2, dq3), _along(T0, T_H + 5, dq1, dq2, dq3))
                dc = (_along(T0, T_C, dq1, dq2, dq3)
                      + T0[T_DCDW] * dd1 + T0[T_DCDW + 3] * dd2 + T0[T_DCDW + 6] * dd3,
                      _along(T0, T_C + 1, dq1, dq2, dq3)
                      + T0[T_DCDW + 1] * dd1 + T0[T_DCDW + 4] * dd2 + T0[T_DCDW + 7] * dd3,
                      _along(T0, T_C + 2, dq1, dq2, dq3)
                      + T0[T_DCDW + 2] * dd1 + T0[T_DCDW + 5] * dd2 + T0[T_DCDW + 8] * dd3)
                dt1 = dH[0] * a1 + dH[1] * a2 + dH[2] * a3 + H11 * da1 + H12 * da2 + H13 * da3 + dc[0]
                dt2 = dH[1] * a1 + dH[3] * a2 + dH[4] * a3 + H12 * da1 + H22 * da2 + H23 * da3 + dc[1]
                dt3 = dH[2] * a1 + dH[4] * a2 + dH[5] * a3 + H13 * da1 + H23 * da2 + H33 * da3 + dc[2]
                tan[D_SMOOTH, l] += (tau1 * dt1 / r1 + tau2 * dt2 / r2 + tau3 * dt3 / r3) * dt
                du1, du2, du3 = dq1 + dd1 * dt + da1 * half, dq2 + dd2 * dt + da2 * half, dq3 + dd3 * dt + da3 * half
                dG1, dG2, dG3 = _along(T1, T_F, du1, du2, du3), _along(T1, T_F + 1, du1, du2, du3), _along(
                    T1, T_F + 2, du1, du2, du3)
                dF1, dF2, dF3 = _along(T0, T_F, dq1, dq2, dq3), _along(T0, T_F + 1, dq1, dq2, dq3), _along(
                    T0, T_F + 2, dq1, dq2, dq3)
                dv0 = dq0 + 0.5 * dt * (dF1 * d1 + dF2 * d2 + dF3 * d3 + F1 * dd1 + F2 * dd2 + F3 * dd3
                                        + dG1 * w1 + dG2 * w2 + dG3 * w3 + G1 * dw1 + G2 * dw2 + G3 * dw3)
                dgbx, dgby = _along(T1, T_HAND, du1, du2, du3), _along(T1, T_HAND + 1, du1, du2, du3)
                dgx = cos1 * dgbx - sin1 * dgby - (gy - cy) * dv0
                dgy = sin1 * dgbx + cos1 * dgby + (gx - cx) * dv0
                derr = -(fx * dgx + fy * dgy) / err if err > 0.0 else 0.0
                if err > max_error:
                    tan[D_MAX, l] = derr
                tan[D_ERR, l] = derr
                tan[D_Q, l], tan[D_Q + 1, l], tan[D_Q + 2, l] = du1, du2, du3
                tan[D_QD, l], tan[D_QD + 1, l], tan[D_QD + 2, l] = dw1, dw2, dw3
                tan[D_Q0, l] = dv0
        error = err
        step_max = max(step_max, err)
        max_error = max(max_error, err)
        if rules.is_diverged(err, div):  # the row keeps its last finite state
            alive = False
            break
        q1, q2, q3, d1, d2, d3, q0 = u1, u2, u3, w1, w2, w3, v0
        T0[:] = T1[:]
    st.q[0], st.q[1], st.q[2], st.qd[0], st.qd[1], st.qd[2], st.q0 = q1, q2, q3, d1, d2, d3, q0
    st.nu[0], st.nu[1], st.nu[2] = e1, e2, e3
    st.step = k + 1
    st.torque += torque
    st.smooth += smooth
    st.max_error = max_error
    st.error = error
    st.alive = alive
    for l in range(lanes):
        tan[D_NU, l], tan[D_NU + 1, l], tan[D_NU + 2, l] = dnu_new[0, l], dnu_new[1, l], dnu_new[2, l]
    out[S_TORQUE], out[S_SMOOTH], out[S_MAX_ERROR], out[S_ERROR] = torque, smooth, step_max, error
    out[S_TAU], out[S_TAU + 1], out[S_TAU + 2] = tau1, tau2, tau3


@njit(cache=True)
def state_terms(m, st, T, jacobian: bool) -> None:
    """The terms (with their Jacobian) at a twin state's (q, q̇) into ``T``."""
    terms(m, st.q[0], st.q[1], st.q[2], st.qd[0], st.qd[1], st.qd[2], T, jacobian)


@njit(cache=True)
def is_done(loop, st) -> bool:
    """The row's episode has ended: time is up or it diverged."""
    return st.step >= int(loop[3]) or not st.alive


# ---------------------------------------------------------------------------- profiles
@njit(cache=True)
def null_speed_action(loop, T, speed: float, nu):
    """ν [3, rad/s] of a null speed s [rad/s] along n(q): the env action s·n/ν_max, clipped to
    [−1, 1], times ν_max (``NullProfilePolicy``'s replay); returns (n1, n2, n3, norm, clipped [3])."""
    nu_max = loop[8]
    n1, n2, n3, norm = null_vector(T)
    a = (speed * n1 / nu_max, speed * n2 / nu_max, speed * n3 / nu_max)
    c1, c2, c3 = min(max(a[0], -1.0), 1.0), min(max(a[1], -1.0), 1.0), min(max(a[2], -1.0), 1.0)
    nu[0], nu[1], nu[2] = nu_max * c1, nu_max * c2, nu_max * c3
    return n1, n2, n3, norm, (c1 == a[0], c2 == a[1], c3 == a[2])


@njit(cache=True)
def rollout_profile(m, loop, task, st, speeds, T0, T1, out) -> None:
    """Run the row's episode to its end, replaying null speeds ``speeds`` [n_steps] (rad/s, one per
    agent step; those before ``st.step`` unused), in place. ``T0``, ``T1`` [T_SIZE], ``out`` [S_SIZE]."""
    nu = np.empty(3)
    empty = np.empty((D_SIZE, 0))
    none = np.empty((3, 0))
    state_terms(m, st, T0, False)  # twin_step leaves T0 at each new state
    while not is_done(loop, st):
        null_speed_action(loop, T0, speeds[st.step], nu)
        twin_step(m, loop, task, st, nu, T0, T1, out, empty, none, 0)


@njit(cache=True)
def profile_objective(m, loop, task, st, offset, basis, coefficients, weights, grad, T0, T1, out) -> float:
    """The solver's and ``mpc``'s objective of a null-speed profile, and its exact gradient.

    The profile's null speed at agent step k is s_k = offset[k] + basis[k] · coefficients (any affine
    family: a B-spline over the episode, or corrections to a plan over the steps left); the row's
    episode runs from ``st`` (in place) to its end. The objective is the smooth torque
    ∫Σ(√(τ² + ε²) − ε)dt of the steps run, plus
    weights[0]·((100·relu(e_final − weights[1]))² + (100·relu(e_max − weights[2]))²) on hand
    errors [m] past the allowances; +∞ if the row diverges.

    Args:
        offset: [n_steps] [rad/s]; basis: [n_steps × P]; coefficients: [P] [rad/s]; weights: [3].
        grad: [P] ∂f/∂coefficients (forward mode, one lane per coefficient), written when it has P
            entries (an empty one: no gradient). A coefficient's lane starts at its basis column's
            first nonzero step (columns in that order, as a B-spline's): before it, its tangent is zero.
        T0, T1: [T_SIZE] scratch; out: [S_SIZE] scratch.
    """
    P = coefficients.shape[0]
    lanes = P if grad.shape[0] > 0 else 0
    tan = np.zeros((D_SIZE, lanes))
    dnu = np.zeros((3, lanes))
    nu = np.empty(3)
    first = np.empty(lanes, dtype=np.int64)  # each lane's first step with a nonzero basis entry
    ordered = True
    for l in range(lanes):
        first[l] = basis.shape[0]
        for k in range(basis.shape[0]):
            if basis[k, l] != 0.0:
                first[l] = k
                break
        if l > 0 and first[l] < first[l - 1]:
            ordered = False
    smooth0 = st.smooth
    state_terms(m, st, T0, lanes > 0)  # twin_step leaves T0 at each new state
    while not is_done(loop, st):
        k = st.step
        speed = offset[k]
        for l in range(P):
            speed += basis[k, l] * coefficients[l]
        n1, n2, n3, norm, free = null_speed_action(loop, T0, speed, nu)
        active = lanes
        if ordered:
            active = 0
            while active < lanes and first[active] <= k:
                active += 1
        for l in range(active):  # dν = [not clipped]·(ds n + s dn)
            dq1, dq2, dq3 = tan[D_Q, l], tan[D_Q + 1, l], tan[D_Q + 2, l]
            dJ = (_along(T0, T_J, dq1, dq2, dq3), _along(T0, T_J + 1, dq1, dq2, dq3),
                  _along(T0, T_J + 2, dq1, dq2, dq3), _along(T0, T_J + 3, dq1, dq2, dq3),
                  _along(T0, T_J + 4, dq1, dq2, dq3), _along(T0, T_J + 5, dq1, dq2, dq3))
            g1, g2, g3 = null_vector_tangent(T0, n1, n2, n3, norm, dJ)
            dspeed = basis[k, l]
            dnu[0, l] = (dspeed * n1 + speed * g1) if free[0] else 0.0
            dnu[1, l] = (dspeed * n2 + speed * g2) if free[1] else 0.0
            dnu[2, l] = (dspeed * n3 + speed * g3) if free[2] else 0.0
        twin_step(m, loop, task, st, nu, T0, T1, out, tan, dnu, active)
    if not st.alive:
        for l in range(lanes):
            grad[l] = 0.0
        return math.inf
    w, final_allow, max_allow = weights[0], weights[1], weights[2]
    final_excess = 100.0 * max(st.error - final_allow, 0.0)
    max_excess = 100.0 * max(st.max_error - max_allow, 0.0)
    for l in range(lanes):
        grad[l] = tan[D_SMOOTH, l] + w * 200.0 * (final_excess * tan[D_ERR, l] + max_excess * tan[D_MAX, l])
    return st.smooth - smooth0 + w * (final_excess * final_excess + max_excess * max_excess)


@njit(cache=True)
def profile_objectives(m, loop, tasks, states, offsets, basis, coefficients, weights, f, grad) -> None:
    """:func:`profile_objective` of B rows: tasks, states [B] (advanced in place), offsets [B × n_steps],
    coefficients [B × P], f [B], grad [B × P] (or [B × 0]: no gradient). ``basis`` [n_steps × P] is shared."""
    T0, T1, out = np.empty(T_SIZE), np.empty(T_SIZE), np.empty(S_SIZE)
    for b in range(tasks.shape[0]):
        f[b] = profile_objective(m, loop, tasks[b], states[b], offsets[b], basis, coefficients[b], weights, grad[b],
                                 T0, T1, out)


@njit(cache=True)
def rollout_profiles(m, loop, tasks, states, speeds) -> None:
    """:func:`rollout_profile` of B rows: tasks, states [B] (in place), speeds [B × n_steps]."""
    T0, T1, out = np.empty(T_SIZE), np.empty(T_SIZE), np.empty(S_SIZE)
    for b in range(tasks.shape[0]):
        rollout_profile(m, loop, tasks[b], states[b], speeds[b], T0, T1, out)


@njit(cache=True)
def step_rows(m, loop, tasks, states, nu, rows, out) -> None:
    """One agent step of the rows of ``rows`` [B] bool with ν [B × 3] (rad/s); ``out`` [B × S_SIZE]."""
    T0, T1 = np.empty(T_SIZE), np.empty(T_SIZE)
    empty = np.empty((D_SIZE, 0))
    none = np.empty((3, 0))
    for b in range(tasks.shape[0]):
        if rows[b]:
            state_terms(m, states[b], T0, False)
            twin_step(m, loop, tasks[b], states[b], nu[b], T0, T1, out[b], empty, none, 0)


# --------------------------------------------------------------------------------- the DME
#: What :func:`dme_sensitivity` writes: G_b (a, b, c) in the base frame, the inertial major axis α,
#: λ_min, λ_max, h [3] (the axis rate per joint rate, base rotation included: α̇ = h·q̇, eq. 19), and
#: ∂G_b/∂q̃_k (a, b, c) for k = q0 (attitude), q1, q2, q3.
E_G, E_ALPHA, E_LAM_MIN, E_LAM_MAX, E_H, E_DG = 0, 3, 4, 5, 6, 9
E_SIZE = E_DG + 12


@njit(cache=True)
def dme_sensitivity(T, q0: float, gap_damping: float, out) -> None:
    """The DME (eq. 7) and its major axis's sensitivity (eqs. 8–19) from a terms vector with its Jacobian.

    B = H* J*⁺ [3×2], G_b = BᵀB; along joint j, dB = (dH − B dJ) J*⁺ + H*(I − J*⁺J*) dJᵀ A⁻¹ with
    A = J*J*ᵀ + μ²I, dG = dBᵀB + BᵀdB; the attitude turns G rigidly (∂G/∂q0 = SG − GS). ``out`` [E_SIZE].
    """
    J = (T[T_J], T[T_J + 1], T[T_J + 2], T[T_J + 3], T[T_J + 4], T[T_J + 5])
    P, gram = pinv(J[0], J[1], J[2], J[3], J[4], J[5])
    ia, ib, ic = gram[0], gram[1], gram[2]
    H = ((T[T_H], T[T_H + 1], T[T_H + 2]), (T[T_H + 1], T[T_H + 3], T[T_H + 4]), (T[T_H + 2], T[T_H + 4], T[T_H + 5]))
    B0 = (H[0][0] * P[0] + H[0][1] * P[2] + H[0][2] * P[4], H[1][0] * P[0] + H[1][1] * P[2] + H[1][2] * P[4],
          H[2][0] * P[0] + H[2][1] * P[2] + H[2][2] * P[4])  # column 0 of B = H* J*⁺
    B1 = (H[0][0] * P[1] + H[0][1] * P[3] + H[0][2] * P[5], H[1][0] * P[1] + H[1][1] * P[3] + H[1][2] * P[5],
          H[2][0] * P[1] + H[2][1] * P[3] + H[2][2] * P[5])
    a = B0[0] * B0[0] + B0[1] * B0[1] + B0[2] * B0[2]  # eq. 7: G = BᵀB
    b = B0[0] * B1[0] + B0[1] * B1[1] + B0[2] * B1[2]
    c = B1[0] * B1[0] + B1[1] * B1[1] + B1[2] * B1[2]
    alpha_b, lam_min, lam_max = dme.major_axis_of(a, b, c)
    out[E_G], out[E_G + 1], out[E_G + 2] = a, b, c
    out[E_ALPHA], out[E_LAM_MIN], out[E_LAM_MAX] = dme.wrap_axis(alpha_b + q0), lam_min, lam_max
    out[E_DG], out[E_DG + 1], out[E_DG + 2] = -2.0 * b, a - c, 2.0 * b  # ∂G/∂q0 = SG − GS
    a0 = dme.axis_rate(alpha_b, lam_min, lam_max, -2.0 * b, a - c, 2.0 * b, gap_damping)
    for j in range(3):
        dJ = (_column(T, j, T_J), _column(T, j, T_J + 1), _column(T, j, T_J + 2), _column(T, j, T_J + 3),
              _column(T, j, T_J + 4), _column(T, j, T_J + 5))
        dH = ((_column(T, j, T_H), _column(T, j, T_H + 1), _column(T, j, T_H + 2)),
              (_column(T, j, T_H + 1), _column(T, j, T_H + 3), _column(T, j, T_H + 4)),
              (_column(T, j, T_H + 2), _column(T, j, T_H + 4), _column(T, j, T_H + 5)))
        da = db = dc = 0.0
        for r in range(3):
            # row r of X = dH − B dJ and of HN = H − B J (3×3), then of dB = X J*⁺ + HN dJᵀ A⁻¹ (3×2)
            X = (dH[r][0] - (B0[r] * dJ[0] + B1[r] * dJ[3]), dH[r][1] - (B0[r] * dJ[1] + B1[r] * dJ[4]),
                 dH[r][2] - (B0[r] * dJ[2] + B1[r] * dJ[5]))
            N = (H[r][0] - (B0[r] * J[0] + B1[r] * J[3]), H[r][1] - (B0[r] * J[1] + B1[r] * J[4]),
                 H[r][2] - (B0[r] * J[2] + B1[r] * J[5]))
            y0 = N[0] * dJ[0] + N[1] * dJ[1] + N[2] * dJ[2]  # HN dJᵀ, columns x and y
            y1 = N[0] * dJ[3] + N[1] * dJ[4] + N[2] * dJ[5]
            dB0 = X[0] * P[0] + X[1] * P[2] + X[2] * P[4] + y0 * ia + y1 * ib
            dB1 = X[0] * P[1] + X[1] * P[3] + X[2] * P[5] + y0 * ib + y1 * ic
            da += 2.0 * dB0 * B0[r]
            db += dB0 * B1[r] + B0[r] * dB1
            dc += 2.0 * dB1 * B1[r]
        out[E_DG + 3 * (j + 1)], out[E_DG + 3 * (j + 1) + 1], out[E_DG + 3 * (j + 1) + 2] = da, db, dc
        # eq. 19: h_j = a_j + a_0 f_j, the axis turn per joint rate with the base's reaction
        out[E_H + j] = dme.axis_rate(alpha_b, lam_min, lam_max, da, db, dc, gap_damping) + a0 * T[T_F + j]


@njit(cache=True)
def observe(m, loop, task, q0, q1, q2, q3, w1, w2, w3, hx, hy, step, prev, T, E, obs) -> float:
    """The env's 31 observations (``rules.write_observation``) of one state into ``obs``; returns |δ| [rad].

    The state: attitude and joints q0 … q3 [rad], joint rates w [rad/s] (MuJoCo's, or the twin's q̇_d),
    the hand (hx, hy) [m], the agent step and the previous action [3]; ``task`` a :data:`TASK_DTYPE`
    record. ``T`` [T_SIZE] and ``E`` [E_SIZE] are filled with the terms and the DME sensitivity.
    """
    agent_dt, duration = loop[1], loop[4]
    t = step * agent_dt
    s, ds = rules.min_jerk(t, duration)
    sx, sy, dx, dy = task.start[0], task.start[1], task.delta[0], task.delta[1]
    length = math.sqrt(dx * dx + dy * dy)
    ux, uy = dx / length, dy / length
    terms(m, q1, q2, q3, w1, w2, w3, T, True)
    dme_sensitivity(T, q0, dme.GAP_DAMPING, E)
    n1, n2, n3, _ = null_vector(T)
    delta = dme.signed_deviation(E[E_ALPHA], ux, uy)
    ratio = max(E[E_LAM_MAX], 1e-300) / max(E[E_LAM_MIN], 1e-300)
    rules.write_observation(obs, q0, q1, q2, q3, w1, w2, w3, t / duration, sx + dx * s - hx, sy + dy * s - hy,
                            dx * ds, dy * ds, sx + dx - hx, sy + dy - hy, ux, uy, delta, math.log(ratio), n1, n2, n3,
                            E[E_H] * n1 + E[E_H + 1] * n2 + E[E_H + 2] * n3, prev[0], prev[1], prev[2])
    return abs(delta)


@njit(cache=True)
def twin_hand(task, st, T) -> tuple[float, float]:
    """The twin's hand [m], inertial frame: the system's CoM plus R(q0) times the base frame's (``T``)."""
    cos0, sin0 = math.cos(st.q0), math.sin(st.q0)
    return (task.com[0] + cos0 * T[T_HAND] - sin0 * T[T_HAND + 1],
            task.com[1] + sin0 * T[T_HAND] + cos0 * T[T_HAND + 1])


#: Columns of :func:`vector_step`'s per-row info: the step's ∫Σ|τ|dt [N·m·s], the hand error at its end
#: and the largest over its ticks [m], |δ| [rad], the last tick's τ [3, N·m], whether the action was
#: clipped, diverged, succeeded, and the reward's three terms.
V_TORQUE, V_ERROR, V_MAX_ERROR, V_DEVIATION, V_TAU, V_CLIPPED, V_DIVERGED, V_SUCCESS, V_REWARDS = 0, 1, 2, 3, 4, 7, 8, 9, 10
V_SIZE = 13


@njit(cache=True)
def observe_rows(m, loop, tasks, states, prev_actions, obs, deviation) -> None:
    """The 31 observations [B × 31] and |δ| [B] of B twin states (zeros and NaN once diverged)."""
    T, E = np.empty(T_SIZE), np.empty(E_SIZE)
    for b in range(tasks.shape[0]):
        st = states[b]
        if not st.alive:
            obs[b, :] = 0.0
            deviation[b] = math.nan
            continue
        terms(m, st.q[0], st.q[1], st.q[2], st.qd[0], st.qd[1], st.qd[2], T, False)
        hx, hy = twin_hand(tasks[b], st, T)
        deviation[b] = observe(m, loop, tasks[b], st.q0, st.q[0], st.q[1], st.q[2], st.qd[0], st.qd[1], st.qd[2],
                               hx, hy, st.step, prev_actions[b], T, E, obs[b])


@njit(cache=True)
def vector_step(m, loop, tasks, states, actions, rows, prev_actions, obs, reward, terminated, truncated, info) -> None:
    """One agent step of the env on the twin for the rows of ``rows`` [B] bool: the env's action
    semantics (``actions`` [B × 3] clipped to [−1, 1], ν = ν_max × action), reward terms, episode end,
    success and observation, all from the one definition in ``envs.rules``.

    Writes ``prev_actions`` [B × 3] (the clipped actions), ``obs`` [B × 31], ``reward``, ``terminated``,
    ``truncated`` [B] and ``info`` [B × V_SIZE] (``V_*`` columns) of the stepped rows; the others keep
    their state and get reward 0.
    """
    nu_max, n_steps = loop[8], int(loop[3])
    div, final_limit, max_limit = loop[9], loop[10], loop[11]
    torque_w, tracking_w, failure = loop[13], loop[14], loop[15]
    T0, T1, out, E = np.empty(T_SIZE), np.empty(T_SIZE), np.empty(S_SIZE), np.empty(E_SIZE)
    nu = np.empty(3)
    empty = np.empty((D_SIZE, 0))
    none = np.empty((3, 0))
    for b in range(tasks.shape[0]):
        reward[b] = 0.0
        terminated[b] = truncated[b] = False
        if not rows[b]:
            continue
        st, task = states[b], tasks[b]
        clipped = False
        for i in range(3):
            a = min(max(actions[b, i], -1.0), 1.0)
            clipped = clipped or a != actions[b, i]
            prev_actions[b, i] = a
            nu[i] = nu_max * a
        state_terms(m, st, T0, False)
        twin_step(m, loop, task, st, nu, T0, T1, out, empty, none, 0)
        diverged = not st.alive
        ended = diverged or st.step >= n_steps
        error = math.nan if diverged else out[S_ERROR]
        success = rules.is_success(ended and not diverged, error, st.max_error, final_limit, max_limit)
        r, r_torque, r_tracking, r_failure = rules.reward_terms(out[S_TORQUE], error, diverged, ended, success,
                                                                torque_w, tracking_w, failure, div)
        reward[b] = r
        terminated[b] = diverged
        truncated[b] = ended and not diverged
        if diverged:
            obs[b, :] = 0.0
            info[b, V_DEVIATION] = math.nan
        else:
            hx, hy = twin_hand(task, st, T0)
            info[b, V_DEVIATION] = observe(m, loop, task, st.q0, st.q[0], st.q[1], st.q[2], st.qd[0], st.qd[1],
                                           st.qd[2], hx, hy, st.step, prev_actions[b], T1, E, obs[b])
        info[b, V_TORQUE], info[b, V_ERROR], info[b, V_MAX_ERROR] = out[S_TORQUE], error, out[S_MAX_ERROR]
        info[b, V_TAU], info[b, V_TAU + 1], info[b, V_TAU + 2] = out[S_TAU], out[S_TAU + 1], out[S_TAU + 2]
        info[b, V_CLIPPED] = 1.0 if clipped else 0.0
        info[b, V_DIVERGED] = 1.0 if diverged else 0.0
        info[b, V_SUCCESS] = 1.0 if success else 0.0
        info[b, V_REWARDS], info[b, V_REWARDS + 1], info[b, V_REWARDS + 2] = r_torque, r_tracking, r_failure


# ------------------------------------------------------------------------- analytic laws
@njit(cache=True)
def reaction_null_speed(T, q0: float, vdx: float, vdy: float, gain: float, damping: float, max_speed: float) -> float:
    """The reaction-null-space law's null speed s [rad/s]: the base rate q̇0 = F q̇ (eq. 16) of
    q̇ = J*⁺v_d + s·n is zero for s = −F J*⁺v_d / (F n); damped and bounded,

        s = −gain · (F J*⁺ v_d)(F n) / ((F n)² + μ²),   |s| ≤ max_speed,

    with ``T`` the terms at the state, q0 its attitude and v_d [m/s] inertial."""
    cos0, sin0 = math.cos(q0), math.sin(q0)
    J = rotated_jacobian(T, cos0, sin0)
    P, _ = pinv(J[0], J[1], J[2], J[3], J[4], J[5])
    n1, n2, n3, _ = null_vector(T)
    F1, F2, F3 = T[T_F], T[T_F + 1], T[T_F + 2]
    base_rate = (F1 * (P[0] * vdx + P[1] * vdy) + F2 * (P[2] * vdx + P[3] * vdy)
                 + F3 * (P[4] * vdx + P[5] * vdy))  # eq. 16 for q̇ = J*⁺v_d
    f_n = F1 * n1 + F2 * n2 + F3 * n3
    s = -gain * base_rate * f_n / (f_n * f_n + damping * damping)
    return min(max(s, -max_speed), max_speed)


@njit(cache=True)
def twin_desired_hand_velocity(m, loop, task, st, T) -> tuple[float, float]:
    """v_d = ṗ_ref + K_e (p_ref − p) [m/s] at the start of the row's agent step (``T`` its terms)."""
    s, ds = rules.min_jerk(st.step * loop[1], loop[4])
    hx, hy = twin_hand(task, st, T)
    k_e = loop[5]
    return (task.delta[0] * ds + k_e * (task.start[0] + task.delta[0] * s - hx),
            task.delta[1] * ds + k_e * (task.start[1] + task.delta[1] * s - hy))


@njit(cache=True)
def rollout_reaction_null_space(m, loop, tasks, states, gain: float, damping: float, max_speed: float,
                                speeds) -> None:
    """Run B rows to their ends under :func:`reaction_null_speed`, in place; ``speeds`` [B × n_steps]
    records each step's s [rad/s] (the env action is s·n/ν_max, clipped, as the policy's)."""
    T0, T1, out = np.empty(T_SIZE), np.empty(T_SIZE), np.empty(S_SIZE)
    nu = np.empty(3)
    empty = np.empty((D_SIZE, 0))
    none = np.empty((3, 0))
    for b in range(tasks.shape[0]):
        st, task = states[b], tasks[b]
        state_terms(m, st, T0, False)
        while not is_done(loop, st):
            vdx, vdy = twin_desired_hand_velocity(m, loop, task, st, T0)
            s = reaction_null_speed(T0, st.q0, vdx, vdy, gain, damping, max_speed)
            speeds[b, st.step] = s
            null_speed_action(loop, T0, s, nu)
            twin_step(m, loop, task, st, nu, T0, T1, out, empty, none, 0)


@njit(cache=True)
def dme_null_velocity(T, E, q0: float, vdx: float, vdy: float, ux: float, uy: float, gain: float,
                      h_damping: float, out) -> None:
    """The DME law's null-space joint velocity ν [3, rad/s] (eqs. 20–23) into ``out``.

    ν = H̃⁺_μ (φ̇_id − H J*⁺ v_d) with H̃ = H (I − J*⁺J*) (eq. 23) and φ̇_id = α̇_id φ⊥,
    α̇_id = −gain·δ (δ the signed deviation of the major axis from the motion direction (ux, uy)).
    H = φ⊥ hᵀ and I − J*⁺J* = n nᵀ make H̃ = φ⊥ (h·n) nᵀ rank one with singular value |h·n|, so
    H̃⁺_μ = n (h·n)/((h·n)² + μ²) φ⊥ᵀ and ν = n (h·n)(α̇_id − h·J*⁺v_d)/((h·n)² + μ²). ``T`` and ``E``
    are the state's terms (with their Jacobian) and :func:`dme_sensitivity`; v_d [m/s], inertial.
    """
    J = rotated_jacobian(T, math.cos(q0), math.sin(q0))
    P, _ = pinv(J[0], J[1], J[2], J[3], J[4], J[5])
    u1, u2, u3 = P[0] * vdx + P[1] * vdy, P[2] * vdx + P[3] * vdy, P[4] * vdx + P[5] * vdy  # J*⁺v_d
    n1, n2, n3, _ = null_vector(T)
    h1, h2, h3 = E[E_H], E[E_H + 1], E[E_H + 2]
    s = h1 * n1 + h2 * n2 + h3 * n3  # the axis turn per unit null motion
    rate = -gain * dme.signed_deviation(E[E_ALPHA], ux, uy)  # α̇_id
    coef = s * (rate - (h1 * u1 + h2 * u2 + h3 * u3)) / (s * s + h_damping * h_damping)  # eq. 22's term
    out[0], out[1], out[2] = coef * n1, coef * n2, coef * n3


@njit(cache=True)
def dme_gradient_velocity(T, E, q0: float, ux: float, uy: float, gain: float, out) -> None:
    """ν = −gain · ∇_q log(dᵀGd) [3, rad/s] into ``out``: descent on the squared torque per unit hand
    acceleration along the motion direction d = (ux, uy), the base's rotation included (∂/∂q_k + F_k ∂/∂q0).
    ``T`` and ``E`` as for :func:`dme_null_velocity`."""
    cos0, sin0 = math.cos(q0), math.sin(q0)
    bx, by = cos0 * ux + sin0 * uy, -sin0 * ux + cos0 * uy  # d in the base frame
    a, b, c = E[E_G], E[E_G + 1], E[E_G + 2]
    cost = max(a * bx * bx + 2.0 * b * bx * by + c * by * by, 1e-300)
    grads = np.empty(4)
    for k in range(4):
        da, db, dc = E[E_DG + 3 * k], E[E_DG + 3 * k + 1], E[E_DG + 3 * k + 2]
        grads[k] = da * bx * bx + 2.0 * db * bx * by + dc * by * by
    for j in range(3):
        out[j] = -gain * (grads[j + 1] + grads[0] * T[T_F + j]) / cost


@njit(cache=True)
def record_profiles(m, loop, tasks, states, speeds, observations) -> None:
    """:func:`rollout_profiles`, recording the env's observations [B × n_steps × 31] at the start of
    every agent step (zeros after a row's end); the previous action is the last step's ν / ν_max."""
    T0, T1, T, E, out = np.empty(T_SIZE), np.empty(T_SIZE), np.empty(T_SIZE), np.empty(E_SIZE), np.empty(S_SIZE)
    nu = np.empty(3)
    prev = np.empty(3)
    empty = np.empty((D_SIZE, 0))
    none = np.empty((3, 0))
    nu_max = loop[8]
    for b in range(tasks.shape[0]):
        st, task = states[b], tasks[b]
        state_terms(m, st, T0, False)
        while not is_done(loop, st):
            hx, hy = twin_hand(task, st, T0)
            for i in range(3):
                prev[i] = st.nu[i] / nu_max
            observe(m, loop, task, st.q0, st.q[0], st.q[1], st.q[2], st.qd[0], st.qd[1], st.qd[2], hx, hy, st.step,
                    prev, T, E, observations[b, st.step])
            null_speed_action(loop, T0, speeds[b, st.step], nu)
            twin_step(m, loop, task, st, nu, T0, T1, out, empty, none, 0)


# ------------------------------------------------------------------------- a learned actor
#: Hidden-layer activations of :func:`rollout_actors`' network (SB3's ``activation_fn``).
ACTIVATION_TANH, ACTIVATION_RELU = 0, 1


@njit(cache=True)
def _actor_mean(weights, biases, activation: int, squash: bool, x, hidden) -> float:
    """The first action of an MLP: hidden layers act(W h + b), a linear head, tanh with ``squash``.

    ``weights``/``biases``: tuples of [out × in] / [out] arrays, the head last; ``x`` the normalized
    input; ``hidden`` [2 × width] scratch. float64 throughout (the torch actor runs float32).
    """
    h = x
    layers = len(weights)
    for layer in range(layers):
        W, bias = weights[layer], biases[layer]
        z = hidden[layer % 2, :W.shape[0]]
        np.dot(W, h, z)
        for i in range(z.shape[0]):
            v = z[i] + bias[i]
            if layer < layers - 1:
                v = math.tanh(v) if activation == ACTIVATION_TANH else max(v, 0.0)
            z[i] = v
        h = z
    return math.tanh(h[0]) if squash else h[0]


@njit(cache=True)
def rollout_actors(m, loop, tasks, states, weights, biases, activation: int, squash: bool, keep, mean, std,
                   clip: float, use_task: bool, speeds) -> None:
    """Run B rows to their ends under a learned actor in the "null_speed" action mode, in place.

    Each agent step: the env's 31 observations (:func:`observe`, as ``Twin.observe``) cast to float32,
    times ``keep`` [31] (0 where the agent drops one), then with ``use_task`` the task [8] (cos, sin of
    q(0), displacement / 2 m), normalized as VecNormalize does, clip((x − mean)/std, ±clip) (``mean``,
    ``std`` [width of x]); the actor's first output a, s = clip(a, ±1), the env action float32(s·n)
    (n the unit null vector), ν = ν_max clip(action). ``speeds`` [B × n_steps] records the null speed
    of each step's action along n [rad/s], as ``policies.twin_rollout.policy_rollout`` does.
    """
    T0, T1, T, E, out = np.empty(T_SIZE), np.empty(T_SIZE), np.empty(T_SIZE), np.empty(E_SIZE), np.empty(S_SIZE)
    obs, prev, nu = np.empty(rules.OBS_SIZE), np.empty(3), np.empty(3)
    x = np.empty(mean.shape[0])
    width = 1
    for W in weights:
        width = max(width, W.shape[0])
    hidden = np.empty((2, width))
    empty = np.empty((D_SIZE, 0))
    none = np.empty((3, 0))
    nu_max = loop[8]
    for b in range(tasks.shape[0]):
        st, task = states[b], tasks[b]
        while not is_done(loop, st):
            state_terms(m, st, T0, False)
            hx, hy = twin_hand(task, st, T0)
            for i in range(3):
                prev[i] = st.nu[i] / nu_max
            observe(m, loop, task, st.q0, st.q[0], st.q[1], st.q[2], st.qd[0], st.qd[1], st.qd[2], hx, hy, st.step,
                    prev, T, E, obs)
            for i in range(rules.OBS_SIZE):
                x[i] = np.float32(obs[i]) * keep[i]
            if use_task:
                for i in range(3):
                    x[rules.OBS_SIZE + i] = np.float32(math.cos(task.q_start[i]))
                    x[rules.OBS_SIZE + 3 + i] = np.float32(math.sin(task.q_start[i]))
                x[rules.OBS_SIZE + 6] = np.float32(task.delta[0] / rules.DISPLACEMENT_SCALE)
                x[rules.OBS_SIZE + 7] = np.float32(task.delta[1] / rules.DISPLACEMENT_SCALE)
            for i in range(x.shape[0]):
                x[i] = min(max((x[i] - mean[i]) / std[i], -clip), clip)
            a = _actor_mean(weights, biases, activation, squash, x, hidden)
            s = min(max(a, -1.0), 1.0)
            along = 0.0
            for i in range(3):
                action = float(np.float32(s * obs[rules.OBS_NULL + i]))
                along += action * obs[rules.OBS_NULL + i]
                nu[i] = nu_max * min(max(action, -1.0), 1.0)
            speeds[b, st.step] = along * nu_max
            twin_step(m, loop, task, st, nu, T0, T1, out, empty, none, 0)


# ----------------------------------------------------------------------------- the env's loop
@njit(cache=True)
def checked_action(action, nu_max: float, nu, clipped) -> int:
    """The env's action rule for one action [3]: ν = ν_max · clip(action, −1, 1) into ``nu`` and the
    clipped action into ``clipped``; returns 1 if it was clipped, 0 if not, −1 if it is not finite."""
    was_clipped = 0
    for i in range(3):
        a = float(action[i])
        if not math.isfinite(a):
            return -1
        c = min(max(a, -1.0), 1.0)
        if c != a:
            was_clipped = 1
        clipped[i] = c
        nu[i] = nu_max * c
    return was_clipped


@njit(cache=True)
def env_desired_hand_velocity(m, loop, task, qpos, step: int) -> tuple[float, float]:
    """v_d = ṗ_ref + K_e (p_ref − p) [m/s] of the MuJoCo env at agent step ``step``, the hand p from ``qpos``."""
    s, ds = rules.min_jerk(step * loop[1], loop[4])
    hx, hy = hand_from_base(m, qpos[0], qpos[1], qpos[2], qpos[3], qpos[4], qpos[5])
    k_e = loop[5]
    return (task.delta[0] * ds + k_e * (task.start[0] + task.delta[0] * s - hx),
            task.delta[1] * ds + k_e * (task.start[1] + task.delta[1] * s - hy))


@njit(cache=True)
def env_observe(m, loop, tasks, qpos, qvel, step: int, prev, T, E, obs) -> float:
    """:func:`observe` of the MuJoCo env's state (``qpos`` [6], ``qvel`` [6], ``tasks`` a TASK_DTYPE array of
    one); the hand by the kernel's kinematics from qpos (MuJoCo's site, to rounding). Returns |δ|."""
    hx, hy = hand_from_base(m, qpos[0], qpos[1], qpos[2], qpos[3], qpos[4], qpos[5])
    return observe(m, loop, tasks[0], qpos[2], qpos[3], qpos[4], qpos[5], qvel[3], qvel[4], qvel[5], hx, hy, step,
                   prev, T, E, obs)


@njit(cache=True)
def dme_expert_velocity(m, loop, tasks, qpos, step: int, T, E, gain: float, h_damping: float, out) -> None:
    """:func:`dme_null_velocity` at the MuJoCo env's state, v_d and the motion direction from its task."""
    task = tasks[0]
    vdx, vdy = env_desired_hand_velocity(m, loop, task, qpos, step)
    length = math.sqrt(task.delta[0] * task.delta[0] + task.delta[1] * task.delta[1])
    dme_null_velocity(T, E, qpos[2], vdx, vdy, task.delta[0] / length, task.delta[1] / length, gain, h_damping, out)
