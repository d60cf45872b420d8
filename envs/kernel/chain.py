"""The planar chain in closed form (numba): J*, H*, c*, F and their Jacobians, the hand and the centre
of mass from the base, the damped J*⁺, the null vector and their tangents.

**Closed-form planar dynamics.** With zero linear momentum the system's centre of mass c is fixed,
and every point of the robot is c + Σ_k V_k u_k(θ_k), a sum over the four bodies (base, links 1–3)
of constant lengths V_k [m] along the unit vectors u_k of their absolute angles θ = P q̄,
q̄ = (q0, q1, q2, q3), P lower-triangular ones. The kinetic energy is

    T = ½ θ̇ᵀ K(θ) θ̇,   K_kl = D_kl cos(θ_k − θ_l) + I_k δ_kl,   D = Σ_b m_b V_b V_bᵀ,

so M̄ = Pᵀ K P [4×4] is the inertia in q̄. Zero angular momentum gives q̇0 = F q̇ with
F = −M̄_0q / M̄_00 (eq. 16), the reduced inertia is H* = M̄_qq − M̄_0qᵀ M̄_0q / M̄_00 (eq. 1's M), and
(zero-momentum Routh reduction) c* = Ȳᵀ Pᵀ C_θ with Ȳ = [F; I], C_θ,k = Σ_l D_kl sin(θ_k − θ_l) θ̇_l²
(eq. 1's h). The hand's generalized Jacobian is J* = Σ_k W_k u_k^⊥ (P Ȳ)_k (eq. 2).

Every constant comes from the MJCF (:func:`chain_model`, :data:`MODEL_FIELDS`); a terms vector
holds the values and their Jacobians at the ``T_*`` offsets.
"""

from __future__ import annotations

from envs import compiled

compiled.configure()
compiled.announce_first_compile()

import math  # noqa: E402

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

from envs import rules  # noqa: E402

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



# 11, 12, 13, 22, 23, 33), F [3], the hand about the system's CoM [2] (base frame), c* [3].
T_J, T_H, T_F, T_HAND, T_C = 0, 6, 12, 15, 17
T_VALUES = 20
#: With the Jacobian: T_VALUES + T_VALUES·j + v holds ∂value_v/∂q_j (c* at fixed rates), and
#: T_DCDW + 3j + i holds ∂c*_i/∂q̇_j.
T_DCDW = T_VALUES * 4
T_SIZE = T_DCDW + 9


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
    """J*_b, H*, F, the hand and c* at joint angles q and rates w (module docstring), base frame, into ``out``
    [T_VALUES, or T_SIZE with ``jacobian``: also every value's derivative in q (c* at fixed w) and c*'s in w,
    exact, along the unit joint directions] at the ``T_*`` offsets."""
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
#: Offsets in the chain's constants of B (hand about the base's CoM) and C (system CoM about it).
M_B0, M_C0 = MODEL_FIELDS.index("B0"), MODEL_FIELDS.index("C0")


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
    return _from_base(m, M_B0, x, y, q0, q1, q2, q3)


@njit(cache=True)
def com_from_base(m, x: float, y: float, q0: float, q1: float, q2: float, q3: float) -> tuple[float, float]:
    """The system's centre of mass [m], inertial frame (as :func:`hand_from_base`, lengths C)."""
    return _from_base(m, M_C0, x, y, q0, q1, q2, q3)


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
def column(T, j: int, v: int) -> float:
    """∂(terms value v)/∂q_j."""
    return T[T_VALUES * (j + 1) + v]


@njit(cache=True)
def along(T, v: int, d1: float, d2: float, d3: float) -> float:
    """Change of terms value v along the joint motion (d1, d2, d3)."""
    return column(T, 0, v) * d1 + column(T, 1, v) * d2 + column(T, 2, v) * d3


