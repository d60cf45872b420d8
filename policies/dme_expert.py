"""The paper's on-line DME controller (§2.3, eqs. 7–23) and a gradient-projection variant."""

from __future__ import annotations

import numpy as np

from envs import dme
from policies.base import Policy


def damped_pinv(A: np.ndarray, damping: float) -> np.ndarray:
    """Damped least-squares inverse Aᵀ(AAᵀ + μ²I)⁻¹, [n×m] for A [m×n].

    Singular values below μ are attenuated instead of inverted, so the gain stays
    bounded by 1/(2μ) where A loses rank. Two-row A (the DME case, H̃ [2×3]) uses the
    closed-form 2×2 inverse; other shapes the SVD, V σ/(σ² + μ²) Uᵀ.
    """
    mu2 = float(damping) ** 2
    if A.ndim == 2 and A.shape[0] == 2 and mu2 > 0.0:
        r0, r1 = A.tolist()
        a0 = sum(x * x for x in r0)
        c0 = sum(y * y for y in r1)
        b = sum(x * y for x, y in zip(r0, r1))
        if len(r0) == 3:
            # det(AAᵀ) = ‖r₀ × r₁‖² (Lagrange's identity): no cancellation when A is (nearly)
            # rank one, which H̃ is.
            (x0, x1, x2), (y0, y1, y2) = r0, r1
            cx, cy, cz = x1 * y2 - x2 * y1, x2 * y0 - x0 * y2, x0 * y1 - x1 * y0
            gram = cx * cx + cy * cy + cz * cz
        else:
            gram = a0 * c0 - b * b
        det = gram + mu2 * (a0 + c0) + mu2 * mu2  # det(AAᵀ + μ²I)
        a, c = a0 + mu2, c0 + mu2
        return A.T.dot(np.array([[c / det, -b / det], [-b / det, a / det]]))
    U, sigma, Vt = np.linalg.svd(A, full_matrices=False)
    return (Vt.T * (sigma / (sigma**2 + mu2))) @ U.T


class DMEExpert(Policy):
    """Task-priority control of the DME major axis (paper eqs. 22–23).

    At every agent step:

    * δ = signed angle from the direction of hand motion d (the task's straight line,
      constant, so defined at rest too) to the major axis, in (−π/2, π/2];
    * desired axis rotation α̇_id = −gain·δ [rad/s], i.e. φ̇_id = α̇_id φ⊥: proportional
      to the signed deviation, turning the axis the short way round;
    * ν = H̃⁺_μ (φ̇_id − H J*⁺ v_d) with H̃ = H (I − J*⁺J*) (eqs. 22–23), H from eq. 19
      and H̃⁺_μ the damped inverse :func:`damped_pinv`.

    The env adds J*⁺v_d itself, so the action is ν/ν_max.

    Default gains were chosen by ``python -m policies.tune_dme`` on training seeds 0–19
    of the random task (never on evaluation seeds): the grid's best was the weakest
    setting, because turning the axis with null motion costs more torque here than the
    alignment saves (median torque ratio to pinv 1.006).

    Args:
        gain: axis-alignment gain [1/s].
        h_damping: μ of the damped inverse of H̃ [rad/rad].
        gap_damping: relative damping of 1/(λ₁ − λ₂) in the eigenvector sensitivity.
    """

    name = "dme"

    def __init__(self, gain: float = 0.01, h_damping: float = 1.0, gap_damping: float = 1e-3) -> None:
        super().__init__()
        for label, value in (("gain", gain), ("h_damping", h_damping), ("gap_damping", gap_damping)):
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"{label} must be positive and finite, got {value!r}")
        self.gain = float(gain)
        self.h_damping = float(h_damping)
        self.gap_damping = float(gap_damping)

    def null_velocity(self) -> np.ndarray:
        """ν [3, rad/s] from the bound env's current state."""
        env = self._bound_env()
        terms = env.terms()
        J_pinv, N = terms.pinv_and_null()
        sens = env.axis_sensitivity(gap_damping=self.gap_damping)
        delta = dme.signed_axis_deviation(sens.axis.alpha, env.motion_direction())
        phidot_id = (-self.gain * delta) * sens.axis.phi_perp
        H_tilde = sens.H.dot(N)  # eq. 23
        rhs = phidot_id - sens.H.dot(J_pinv.dot(env.desired_hand_velocity()))
        return damped_pinv(H_tilde, self.h_damping).dot(rhs)  # eq. 22

    def _action(self, observation: np.ndarray) -> np.ndarray:
        env = self._bound_env()
        return self.null_velocity() / env.nu_max


class DMEGradient(Policy):
    """Gradient projection that shrinks dᵀGd along the direction of hand motion d.

    dᵀGd is the squared (modified) torque per unit hand acceleration along d, so
    descending it makes acceleration along d cheaper. ν = −gain · ∇_q log(dᵀGd), where
    the total gradient includes the base rotation through F:
    ∂/∂q_k + f_k ∂/∂q0. The env's projector keeps ν in the null space.

    The default gain is the best of ``python -m policies.tune_dme`` on training seeds 0–19
    (median torque ratio to pinv 0.9999).

    Args:
        gain: step size [rad²/s] on the log-cost gradient [1/rad].
        gap_damping: unused by the gradient, kept for a uniform constructor.
    """

    name = "dme-gradient"

    def __init__(self, gain: float = 0.01, gap_damping: float = 1e-3) -> None:
        super().__init__()
        if not np.isfinite(gain) or gain <= 0:
            raise ValueError(f"gain must be positive and finite, got {gain!r}")
        self.gain = float(gain)
        self.gap_damping = float(gap_damping)

    def null_velocity(self) -> np.ndarray:
        env = self._bound_env()
        sens = env.axis_sensitivity(gap_damping=self.gap_damping)
        d = np.array(env.motion_direction())  # the task's unit direction, cached by the env
        cost = float(d.dot(sens.G).dot(d))
        grad_partial = sens.dG_dq.dot(d).dot(d)  # [4] dᵀ ∂G/∂q̃_k d, k = (q0, q1, q2, q3)
        grad = (grad_partial[1:] + grad_partial[0] * env.terms().F) / max(cost, 1e-300)
        return -self.gain * grad

    def _action(self, observation: np.ndarray) -> np.ndarray:
        return self.null_velocity() / self._bound_env().nu_max
