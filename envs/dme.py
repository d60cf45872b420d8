"""Dynamic manipulability ellipsoid (DME) of the free-floating arm, and its sensitivity.

The DME is the set of hand accelerations reachable with unit (modified) joint torque,
``v̇ᵀ G v̇ ≤ 1`` (paper eq. 6), with ``G = (J*⁺)ᵀ H*ᵀ H* J*⁺`` [2×2, inertial frame]
(eq. 7). Its **major** axis, the direction of largest acceleration per unit torque, is
the eigenvector of the **smallest** eigenvalue of G.

Angles are in radians in the inertial frame. An axis has no sign, so the deviation
between the axis and a direction lies in [0, π/2].

One damping constant keeps the sensitivity finite: ``gap_damping`` ε turns eq. 9's
1/(λ_i − λ_j) into (λ_i − λ_j)/((λ_i − λ_j)² + ε²), with ε relative to λ_i + λ_j, so
an isotropic DME (λ₁ = λ₂) gives zero sensitivity instead of a division by zero. (The
damping of J*⁺ near the stretched arm belongs to ``envs.dynamics.pseudo_inverse``.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def dme_matrix(J_star: np.ndarray, H_star: np.ndarray, J_pinv: np.ndarray | None = None) -> np.ndarray:
    """G [2×2] from J* [2×3] and H* [3×3] (eq. 7)."""
    if J_pinv is None:
        J_pinv = np.linalg.pinv(J_star)
    B = H_star.dot(J_pinv)  # [3×2]
    return B.T.dot(B)  # eq. 7, H* symmetric


@dataclass(frozen=True)
class MajorAxis:
    """Major axis of the DME.

    Attributes:
        alpha: axis angle [rad], in (−π/2, π/2] (mod π).
        phi: [2] unit eigenvector of the smallest eigenvalue (the major axis).
        phi_perp: [2] unit eigenvector of the largest eigenvalue, phi rotated +90°.
        lam_min, lam_max: eigenvalues of G [1/(m/s²)² per (N·m)²].
    """

    alpha: float
    phi: np.ndarray
    phi_perp: np.ndarray
    lam_min: float
    lam_max: float


def major_axis(G: np.ndarray) -> MajorAxis:
    """Closed-form eigen-decomposition of the symmetric 2×2 ``G``.

    For G = [[a, b], [b, c]] the smallest eigenvalue's eigenvector lies at
    α = ½·atan2(2b, a − c) + π/2.
    """
    (a, b), (_, c) = G.tolist()  # scalar arithmetic: a 2×2 needs no numpy calls
    mean = 0.5 * (a + c)
    radius = math.hypot(0.5 * (a - c), b)
    alpha = wrap_axis(0.5 * math.atan2(2.0 * b, a - c) + 0.5 * np.pi)
    cos_a, sin_a = math.cos(alpha), math.sin(alpha)
    return MajorAxis(alpha=alpha, phi=np.array([cos_a, sin_a]), phi_perp=np.array([-sin_a, cos_a]),
                     lam_min=mean - radius, lam_max=mean + radius)


def wrap_axis(angle: float) -> float:
    """Map an axis angle to (−π/2, π/2]; axes repeat every π."""
    wrapped = (angle + 0.5 * np.pi) % np.pi - 0.5 * np.pi
    return float(wrapped if wrapped != -0.5 * np.pi else 0.5 * np.pi)


def signed_axis_deviation(alpha: float, direction: np.ndarray) -> float:
    """Signed angle [rad] from ``direction`` [2] to the axis at ``alpha``, in (−π/2, π/2]."""
    dx, dy = direction.tolist() if isinstance(direction, np.ndarray) else direction
    return wrap_axis(alpha - math.atan2(dy, dx))


def axis_deviation(alpha: float, direction: np.ndarray) -> float:
    """Unsigned deviation [rad] between the axis and ``direction``, in [0, π/2]."""
    return abs(signed_axis_deviation(alpha, direction))


def dme_derivatives(J_star: np.ndarray, H_star: np.ndarray, dJ_star: np.ndarray, dH_star: np.ndarray,
                    J_pinv: np.ndarray | None = None, gram_inv: np.ndarray | None = None) -> np.ndarray:
    """∂G/∂q_k [K×2×2] from ∂J*/∂q_k [K×2×3] and ∂H*/∂q_k [K×3×3].

    Uses d(J⁺) = −J⁺ dJ J⁺ + (I − J⁺J) dJᵀ A⁻¹ with J⁺ = JᵀA⁻¹, A = JJᵀ for a
    full-row-rank J. The identity also holds for the damped A = JJᵀ + μ²I (constant μ),
    so ``J_pinv`` and ``gram_inv`` [2×2] = A⁻¹ may come from
    :meth:`envs.dynamics.FreeFloatingTerms.pinv`; pass both or neither.
    """
    if J_pinv is None:
        J_pinv = np.linalg.pinv(J_star)
    if gram_inv is None:
        gram_inv = np.linalg.inv(J_star @ J_star.T)
    # ndarray.dot, not @: the same contractions with a third of the call overhead on tiny arrays.
    B = H_star.dot(J_pinv)  # [3×2]
    # dB = dH* J⁺ + H* dJ⁺ = (dH* − B dJ) J⁺ + H*(I − J⁺J) dJᵀ A⁻¹, [k×3×2]
    HN = H_star - B.dot(J_star)
    dB = ((dH_star - B.dot(dJ_star).transpose(1, 0, 2)).dot(J_pinv)
          + dJ_star.dot(HN.T).transpose(0, 2, 1).dot(gram_inv))
    dBtB = dB.transpose(0, 2, 1).dot(B)
    return dBtB + dBtB.transpose(0, 2, 1)


def attitude_derivative(G: np.ndarray) -> np.ndarray:
    """∂G/∂q0 [2×2]: G turns rigidly with the base, G = R G_b Rᵀ, so ∂G/∂q0 = S G − G S.

    For symmetric G = [[a, b], [b, c]]: S G − G S = [[−2b, a − c], [a − c, 2b]].
    """
    (a, b), (_, c) = G.tolist()
    return np.array([[-b - b, a - c], [a - c, b + b]])


@dataclass(frozen=True)
class AxisSensitivity:
    """How the major axis moves with the generalized coordinates.

    Attributes:
        axis: the major axis at this state.
        dphi_dq: [2×4] ∂φ_i/∂q̃_k for q̃ = (q0, q1, q2, q3) (eq. 11).
        H: [2×3] φ̇_i = H q̇ along momentum-conserving motion (eqs. 18–19).
        dalpha_dq: [3] total ∂α/∂q including the base rotation, α̇ = dalpha_dq · q̇.
        dG_dq: [4×2×2] ∂G/∂q̃_k.
        G: [2×2] the DME matrix itself.
    """

    axis: MajorAxis
    dphi_dq: np.ndarray
    H: np.ndarray
    dalpha_dq: np.ndarray
    dG_dq: np.ndarray
    G: np.ndarray


def eigenvector_sensitivity(G: np.ndarray, dG_dq: np.ndarray, F: np.ndarray, gap_damping: float = 1e-3) -> AxisSensitivity:
    """Eigenvector sensitivity of the major axis (paper eqs. 8–19).

    Args:
        G: [2×2] DME matrix.
        dG_dq: [4×2×2] ∂G/∂q̃_k, k = (q0, q1, q2, q3).
        F: [3] attitude row, q̇0 = F q̇ (eq. 16).
        gap_damping: ε relative to λ₁ + λ₂; damps 1/(λ_i − λ_j) (see module docstring).
    """
    axis = major_axis(G)
    # Φ = [φ, φ⊥], oriented so that α̇ is the rotation rate of φ towards φ⊥; i = 0 (the major axis).
    lam0, lam1 = axis.lam_min, axis.lam_max
    eps = gap_damping * (abs(lam0) + abs(lam1))
    gap = lam0 - lam1  # λ_i − λ_j for j = 1
    denom = gap * gap + eps * eps
    inv_gap = gap / denom if denom > 0 else 0.0  # damped 1/(λ_i − λ_j); the j = i term is 0 (eq. 10)
    # a_ji^k = φ_jᵀ ∂G/∂q̃_k φ_i / (λ_i − λ_j)  (eqs. 9, 14): a_0i = 0; a_1i^k for k = q0..q3 below.
    # The rest is on scalars: 2- and 3-vectors cost more in numpy calls than in arithmetic.
    a0, a1, a2, a3 = (x * inv_gap for x in dG_dq.dot(axis.phi).dot(axis.phi_perp).tolist())
    px, py = axis.phi_perp.tolist()
    dphi_dq = np.array([[px * a0, px * a1, px * a2, px * a3],
                        [py * a0, py * a1, py * a2, py * a3]])  # eq. 11, [2×4]: Φ a with a_0i = 0
    # eq. 19: H = Φ [a_ji^k + a_ji^0 f_k]_{jk}; only the j = 1 row is non-zero
    f1, f2, f3 = F.tolist()
    h1, h2, h3 = a1 + a0 * f1, a2 + a0 * f2, a3 + a0 * f3
    H = np.array([[px * h1, px * h2, px * h3], [py * h1, py * h2, py * h3]])  # [2×3]
    # φ̇ = α̇ φ⊥ in the plane, so α̇ = φ⊥ᵀ H q̇.
    dalpha_dq = np.array([px * (px * h) + py * (py * h) for h in (h1, h2, h3)])
    return AxisSensitivity(axis=axis, dphi_dq=dphi_dq, H=H, dalpha_dq=dalpha_dq, dG_dq=dG_dq, G=G)

