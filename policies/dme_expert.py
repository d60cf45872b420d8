"""The paper's on-line DME controller (§2.3, eqs. 7–23) and a gradient-projection variant."""

from __future__ import annotations

import numpy as np

from envs import dme
from policies.base import Policy


def damped_pinv(A: np.ndarray, damping: float) -> np.ndarray:
    """Damped least-squares inverse Aᵀ(AAᵀ + μ²I)⁻¹ via the SVD, [n×m] for A [m×n].

    Singular values below μ are attenuated instead of inverted, so the gain stays
    bounded by 1/(2μ) where A loses rank.
    """
    U, sigma, Vt = np.linalg.svd(A, full_matrices=False)
    return (Vt.T * (sigma / (sigma**2 + damping**2))) @ U.T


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

    Args:
        gain: axis-alignment gain [1/s].
        h_damping: μ of the damped inverse of H̃ [rad/rad].
        gap_damping: relative damping of 1/(λ₁ − λ₂) in the eigenvector sensitivity.
    """

    name = "dme"

    def __init__(self, gain: float = 0.2, h_damping: float = 0.05, gap_damping: float = 1e-3) -> None:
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
        delta = dme.signed_axis_deviation(sens.axis.alpha, env.task.direction)
        phidot_id = -self.gain * delta * sens.axis.phi_perp
        H_tilde = sens.H @ N  # eq. 23
        return damped_pinv(H_tilde, self.h_damping) @ (phidot_id - sens.H @ J_pinv @ env.desired_hand_velocity())  # eq. 22

    def _action(self, observation: np.ndarray) -> np.ndarray:
        env = self._bound_env()
        return self.null_velocity() / env.nu_max


class DMEGradient(Policy):
    """Gradient projection that shrinks dᵀGd along the direction of hand motion d.

    dᵀGd is the squared (modified) torque per unit hand acceleration along d, so
    descending it makes acceleration along d cheaper. ν = −gain · ∇_q log(dᵀGd), where
    the total gradient includes the base rotation through F:
    ∂/∂q_k + f_k ∂/∂q0. The env's projector keeps ν in the null space.

    Args:
        gain: step size [rad²/s] on the log-cost gradient [1/rad].
        gap_damping: unused by the gradient, kept for a uniform constructor.
    """

    name = "dme-gradient"

    def __init__(self, gain: float = 0.2, gap_damping: float = 1e-3) -> None:
        super().__init__()
        if not np.isfinite(gain) or gain <= 0:
            raise ValueError(f"gain must be positive and finite, got {gain!r}")
        self.gain = float(gain)
        self.gap_damping = float(gap_damping)

    def null_velocity(self) -> np.ndarray:
        env = self._bound_env()
        sens = env.axis_sensitivity(gap_damping=self.gap_damping)
        d = env.task.direction
        cost = float(d @ sens.G @ d)
        grad_partial = np.einsum("i,kij,j->k", d, sens.dG_dq, d)  # [4], k = (q0, q1, q2, q3)
        grad = (grad_partial[1:] + grad_partial[0] * env.terms().F) / max(cost, 1e-300)
        return -self.gain * grad

    def _action(self, observation: np.ndarray) -> np.ndarray:
        return self.null_velocity() / self._bound_env().nu_max
