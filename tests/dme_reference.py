"""The DME's textbook formulas in plain NumPy, for the tests (paper eqs. 7 and 9–14)."""

from __future__ import annotations

import numpy as np

_S = np.array([[0.0, -1.0], [1.0, 0.0]])  # rotation by +90°


def dme_matrix(J_star: np.ndarray, H_star: np.ndarray) -> np.ndarray:
    """G = (J*⁺)ᵀ H*ᵀ H* J*⁺ [2×2] (eq. 7) from J* [2×3] and H* [3×3], with NumPy's Moore–Penrose J*⁺."""
    B = H_star @ np.linalg.pinv(J_star)  # [3×2]
    return B.T @ B


def attitude_derivative(G: np.ndarray) -> np.ndarray:
    """∂G/∂q0 [2×2]: G turns rigidly with the base, G(q0) = R(q0) G_b R(q0)ᵀ, so ∂G/∂q0 = S G − G S."""
    return _S @ G - G @ _S


def closed_form_axis_rate(G: np.ndarray, dG: np.ndarray) -> np.ndarray:
    """dα [K] for perturbations dG [K×2×2] of G, from the major axis α = ½·atan2(2b, a − c) + π/2.

    dα = [(a − c)·db − b·(da − dc)] / ((a − c)² + 4b²); the denominator is (λ₁ − λ₂)². Undamped.
    """
    a, b, c = G[0, 0], G[0, 1], G[1, 1]
    da, db, dc = dG[:, 0, 0], dG[:, 0, 1], dG[:, 1, 1]
    return ((a - c) * db - b * (da - dc)) / ((a - c) ** 2 + 4 * b**2)
