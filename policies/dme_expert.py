"""The paper's on-line DME controller (§2.3, eqs. 7–23), its compensation term alone, and a
gradient-projection variant."""

from __future__ import annotations

import numpy as np

from envs import dme
from policies.base import Policy


#: Shipped settings, chosen by ``python -m studies.dme_sweep`` (see :class:`DMEExpert`).
DME_GAIN = 0.003  # [1/s]
DME_H_DAMPING = 0.1  # [rad/rad]
HOLD_H_DAMPING = 0.1  # [rad/rad]


def _check_positive(**values: float) -> None:
    for label, value in values.items():
        if not np.isfinite(value) or value <= 0:
            raise ValueError(f"{label} must be positive and finite, got {value!r}")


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

    H̃ has rank one (H = φ⊥hᵀ, I − J*⁺J* = nnᵀ), with singular value s = |h·n|, the axis
    turn per unit null motion [rad/rad]. The damped inverse keeps s²/(s² + μ²) of the
    undamped law, so μ must stay near or below the s of the states visited, or the law is
    switched off: at the old default μ = 1.0 it kept about 0.7 % on the reference task.

    The defaults come from ``python -m studies.dme_sweep`` on validation seeds 0–19 (never
    on evaluation seeds), by the rule: the lowest median torque ratio to pinv among the
    settings that solve every task pinv solves and keep at least half of the law,
    s²/(s² + μ²) ≥ ½, on the median visited state (README, "Results"). Gain 0.003 with
    μ = 0.1 keeps 63 % there (median s = 0.13) at a median ratio of 1.26 (0.90 on the
    reference task); every setting that keeps half the law costs more than pinv on the
    median validation task, and only a larger μ than the rule allows comes near 1.

    Args:
        gain: axis-alignment gain [1/s].
        h_damping: μ of the damped inverse of H̃ [rad/rad].
        gap_damping: relative damping ε of 1/(λ₁ − λ₂) in the eigenvector sensitivity
            (eqs. 9–10, see :mod:`envs.dme`); it enters H and so ν.
    """

    name = "dme"

    def __init__(self, gain: float = DME_GAIN, h_damping: float = DME_H_DAMPING, gap_damping: float = 1e-3) -> None:
        super().__init__()
        _check_positive(gain=gain)
        self._set_dampings(h_damping, gap_damping)
        self.gain = float(gain)

    def _set_dampings(self, h_damping: float, gap_damping: float) -> None:
        _check_positive(h_damping=h_damping, gap_damping=gap_damping)
        self.h_damping = float(h_damping)
        self.gap_damping = float(gap_damping)

    def h_tilde(self) -> np.ndarray:
        """H̃ = H (I − J*⁺J*) [2×3, rad/rad] at the bound env's state (eq. 23)."""
        env = self._bound_env()
        _, N = env.terms().pinv_and_null()
        return env.axis_sensitivity(gap_damping=self.gap_damping).H.dot(N)  # eq. 23

    def desired_axis_rate(self, delta: float) -> float:
        """α̇_id [rad/s] for the signed deviation δ [rad]: −gain·δ."""
        return -self.gain * delta

    def null_velocity(self) -> np.ndarray:
        """ν [3, rad/s] from the bound env's current state."""
        env = self._bound_env()
        J_pinv, _ = env.terms().pinv_and_null()
        sens = env.axis_sensitivity(gap_damping=self.gap_damping)
        delta = dme.signed_axis_deviation(sens.axis.alpha, env.motion_direction())
        phidot_id = self.desired_axis_rate(delta) * sens.axis.phi_perp
        # eq. 22: φ̇_id minus the axis turn the task motion J*⁺v_d causes (the compensation term)
        rhs = phidot_id - sens.H.dot(J_pinv.dot(env.desired_hand_velocity()))
        return damped_pinv(self.h_tilde(), self.h_damping).dot(rhs)  # eq. 22

    def _action(self, observation: np.ndarray) -> np.ndarray:
        env = self._bound_env()
        return self.null_velocity() / env.nu_max


class DMEHold(DMEExpert):
    """Eq. 22 with φ̇_id = 0: only the compensation term −H J*⁺v_d.

    ν = −H̃⁺_μ H J*⁺ v_d uses the null space to cancel the axis turn the hand motion causes,
    so the axis keeps its initial angle instead of being turned toward the motion. Where
    the DME law saved torque in this model, this term did it (README, "Results").

    μ comes from ``python -m studies.dme_sweep`` by the same rule as :class:`DMEExpert`'s.

    Args:
        h_damping: μ of the damped inverse of H̃ [rad/rad].
        gap_damping: relative damping of 1/(λ₁ − λ₂) in the eigenvector sensitivity.
    """

    name = "dme-hold"

    def __init__(self, h_damping: float = HOLD_H_DAMPING, gap_damping: float = 1e-3) -> None:
        Policy.__init__(self)
        self._set_dampings(h_damping, gap_damping)
        self.gain = 0.0

    def desired_axis_rate(self, delta: float) -> float:
        """α̇_id = 0 [rad/s]: hold the axis, whatever δ is."""
        return 0.0


class DMEGradient(Policy):
    """Gradient projection that shrinks dᵀGd along the direction of hand motion d.

    dᵀGd is the squared (modified) torque per unit hand acceleration along d, so
    descending it makes acceleration along d cheaper. ν = −gain · ∇_q log(dᵀGd), where
    the total gradient includes the base rotation through F:
    ∂/∂q_k + f_k ∂/∂q0. The env's projector keeps ν in the null space.

    It reads only G and ∂G/∂q, which do not depend on the gap damping of the eigenvector
    sensitivity, so it takes none (it reads the env's default sensitivity, the one the
    observation already computed).

    The default gain is the best of ``python -m studies.tune_gains`` on validation seeds
    0–19 (median torque ratio to pinv 0.9999).

    Args:
        gain: step size [rad²/s] on the log-cost gradient [1/rad].
    """

    name = "dme-gradient"

    def __init__(self, gain: float = 0.01) -> None:
        super().__init__()
        _check_positive(gain=gain)
        self.gain = float(gain)

    def null_velocity(self) -> np.ndarray:
        """ν [3, rad/s] from the bound env's current state."""
        env = self._bound_env()
        sens = env.axis_sensitivity()
        d = np.array(env.motion_direction())  # the task's unit direction, cached by the env
        cost = float(d.dot(sens.G).dot(d))
        grad_partial = sens.dG_dq.dot(d).dot(d)  # [4] dᵀ ∂G/∂q̃_k d, k = (q0, q1, q2, q3)
        grad = (grad_partial[1:] + grad_partial[0] * env.terms().F) / max(cost, 1e-300)
        return -self.gain * grad

    def _action(self, observation: np.ndarray) -> np.ndarray:
        return self.null_velocity() / self._bound_env().nu_max
