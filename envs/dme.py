"""Dynamic manipulability ellipsoid (DME) of the free-floating arm, and its sensitivity (§2.1–2.2).

The DME is the set of hand accelerations reachable with unit (modified) joint torque,
``v̇ᵀ G v̇ ≤ 1`` (paper eq. 6), with ``G = (J*⁺)ᵀ H*ᵀ H* J*⁺`` [2×2, inertial frame] (eq. 7).
Its **major** axis, the direction of largest acceleration per unit torque, is the eigenvector of
the **smallest** eigenvalue of G.

Angles are in radians in the inertial frame. An axis has no sign, so the deviation between the
axis and a direction lies in [0, π/2].

One damping constant keeps the sensitivity finite: ``gap_damping`` ε turns eq. 9's
1/(λ_i − λ_j) into (λ_i − λ_j)/((λ_i − λ_j)² + ε²), with ε relative to λ_i + λ_j, so an
isotropic DME (λ₁ = λ₂) gives zero sensitivity instead of a division by zero. (The damping of
J*⁺ near the stretched arm belongs to ``envs.rules.damped_gram_inverse``.)

The scalar functions are compiled (numba) and serve the kernel (``envs.kernel.dme_sensitivity``)
and the DME policies; the NumPy functions below them are the same formulas on arrays, for
figures and tests.
"""

from __future__ import annotations

from envs import compiled

compiled.configure()

import math  # noqa: E402
from dataclasses import dataclass  # noqa: E402

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

#: ε of the eigenvector sensitivity's gap damping used by the observation and the DME policies.
GAP_DAMPING = 1e-3


# ------------------------------------------------------------------------- compiled scalars
@njit(cache=True)
def wrap_axis(angle: float) -> float:
    """Map an axis angle to (−π/2, π/2]; axes repeat every π."""
    wrapped = (angle + 0.5 * math.pi) % math.pi - 0.5 * math.pi
    return 0.5 * math.pi if wrapped == -0.5 * math.pi else wrapped


@njit(cache=True)
def major_axis_of(a: float, b: float, c: float) -> tuple[float, float, float]:
    """(α [rad] in (−π/2, π/2], λ_min, λ_max) of the symmetric G = [[a, b], [b, c]].

    The smallest eigenvalue's eigenvector lies at α = ½·atan2(2b, a − c) + π/2.
    """
    mean = 0.5 * (a + c)
    radius = math.sqrt(0.25 * (a - c) * (a - c) + b * b)
    return wrap_axis(0.5 * math.atan2(2.0 * b, a - c) + 0.5 * math.pi), mean - radius, mean + radius


@njit(cache=True)
def signed_deviation(alpha: float, dx: float, dy: float) -> float:
    """Signed angle [rad] from the direction (dx, dy) to the axis at ``alpha``, in (−π/2, π/2]."""
    return wrap_axis(alpha - math.atan2(dy, dx))


@njit(cache=True)
def axis_rate(alpha: float, lam_min: float, lam_max: float, da: float, db: float, dc: float,
              gap_damping: float) -> float:
    """Turn of the major axis [rad] for a change dG = [[da, db], [db, dc]] of G (eqs. 8–10, 14).

    The eigenvector derivative's coefficient φ⊥ᵀ dG φ / (λ_min − λ_max), with the damped inverse
    gap of the module docstring; φ at ``alpha`` and φ⊥ = φ turned by +90°.
    """
    cs, sn = math.cos(alpha), math.sin(alpha)
    along = cs * sn * (dc - da) + (cs * cs - sn * sn) * db  # φ⊥ᵀ dG φ
    eps = gap_damping * (abs(lam_min) + abs(lam_max))
    gap = lam_min - lam_max
    denom = gap * gap + eps * eps
    return along * gap / denom if denom > 0.0 else 0.0


# ----------------------------------------------------------------------------- NumPy API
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

    @classmethod
    def from_angle(cls, alpha: float, lam_min: float, lam_max: float) -> "MajorAxis":
        c, s = math.cos(alpha), math.sin(alpha)
        return cls(alpha=float(alpha), phi=np.array([c, s]), phi_perp=np.array([-s, c]), lam_min=float(lam_min),
                   lam_max=float(lam_max))


def major_axis(G: np.ndarray) -> MajorAxis:
    """The major axis of the symmetric 2×2 ``G`` (:func:`major_axis_of`)."""
    (a, b), (_, c) = np.asarray(G, dtype=float).tolist()
    return MajorAxis.from_angle(*major_axis_of(a, b, c))


def signed_axis_deviation(alpha: float, direction: np.ndarray) -> float:
    """Signed angle [rad] from ``direction`` [2] to the axis at ``alpha``, in (−π/2, π/2]."""
    dx, dy = np.asarray(direction, dtype=float).tolist()
    return float(signed_deviation(float(alpha), dx, dy))


def axis_deviation(alpha: float, direction: np.ndarray) -> float:
    """Unsigned deviation [rad] between the axis and ``direction``, in [0, π/2]."""
    return abs(signed_axis_deviation(alpha, direction))


@dataclass(frozen=True)
class AxisSensitivity:
    """How the major axis moves with the generalized coordinates (inertial frame).

    Attributes:
        axis: the major axis at this state.
        dphi_dq: [2×4] ∂φ/∂q̃_k for q̃ = (q0, q1, q2, q3) (eq. 11).
        H: [2×3] φ̇ = H q̇ along momentum-conserving motion (eqs. 18–19).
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


def eigenvector_sensitivity(G: np.ndarray, dG_dq: np.ndarray, F: np.ndarray,
                            gap_damping: float = GAP_DAMPING) -> AxisSensitivity:
    """Eigenvector sensitivity of the major axis (paper eqs. 8–19) from G [2×2], ∂G/∂q̃ [4×2×2]
    (q̃ = q0, q1, q2, q3) and the attitude row F [3] (q̇0 = F q̇, eq. 16)."""
    axis = major_axis(G)
    a = np.array([axis_rate(axis.alpha, axis.lam_min, axis.lam_max, d[0, 0], d[0, 1], d[1, 1], gap_damping)
                  for d in np.asarray(dG_dq, dtype=float)])  # eqs. 9, 14: a_1i^k for k = q0..q3
    dphi_dq = np.outer(axis.phi_perp, a)  # eq. 11, Φ a with a_0i = 0
    h = a[1:] + a[0] * np.asarray(F, dtype=float)  # eq. 19: a_k + a_0 f_k
    return AxisSensitivity(axis=axis, dphi_dq=dphi_dq, H=np.outer(axis.phi_perp, h), dalpha_dq=h,
                           dG_dq=np.asarray(dG_dq, dtype=float), G=np.asarray(G, dtype=float))
