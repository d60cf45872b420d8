"""The DME (eq. 7) and its major axis's sensitivity (eqs. 8–19), from a terms vector with its Jacobian
(numba). The scalar eigen-functions are ``envs.dme``'s.
"""

from __future__ import annotations

from envs import compiled

compiled.configure()

from numba import njit  # noqa: E402

from envs import dme  # noqa: E402
from envs.kernel.chain import T_F, T_H, T_J, column, pinv  # noqa: E402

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
        dJ = (column(T, j, T_J), column(T, j, T_J + 1), column(T, j, T_J + 2), column(T, j, T_J + 3),
              column(T, j, T_J + 4), column(T, j, T_J + 5))
        dH = ((column(T, j, T_H), column(T, j, T_H + 1), column(T, j, T_H + 2)),
              (column(T, j, T_H + 1), column(T, j, T_H + 3), column(T, j, T_H + 4)),
              (column(T, j, T_H + 2), column(T, j, T_H + 4), column(T, j, T_H + 5)))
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

