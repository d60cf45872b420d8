"""The paper's on-line DME controller (§2.3, eqs. 7–23), its compensation term alone, and a
gradient-projection variant."""

from __future__ import annotations

import numpy as np

from policies import compiled
from policies.base import Policy

#: Shipped settings, chosen by ``python -m studies.dme_sweep`` (see :class:`DMEExpert`).
DME_GAIN = 0.003  # [1/s]
DME_H_DAMPING = 0.1  # [rad/rad]
HOLD_H_DAMPING = 0.1  # [rad/rad]


def _check_positive(**values: float) -> None:
    for label, value in values.items():
        if not np.isfinite(value) or value <= 0:
            raise ValueError(f"{label} must be positive and finite, got {value!r}")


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
    switched off: μ = 1 keeps about 0.7 % of it on the reference task.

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
        """ν [3, rad/s] from the bound env's current state (``policies.compiled.dme_null_velocity``)."""
        env = self._bound_env()
        nu = np.empty(3)
        compiled.dme_expert_velocity(env.controller_model, env.loop, env.kernel_task, env.data.qpos, env.step_count,
                                     env.kernel_terms(), env.kernel_dme(self.gap_damping), self.gain, self.h_damping,
                                     nu)
        return nu

    def _action(self, observation: np.ndarray) -> np.ndarray:
        return self.null_velocity() / self._bound_env().settings.nu_max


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
        """ν [3, rad/s] from the bound env's current state (``policies.compiled.dme_gradient_velocity``)."""
        env = self._bound_env()
        ux, uy = env.motion_direction()
        nu = np.empty(3)
        compiled.dme_gradient_velocity(env.kernel_terms(), env.kernel_dme(), float(env.data.qpos[2]), ux, uy,
                                       self.gain, nu)
        return nu

    def _action(self, observation: np.ndarray) -> np.ndarray:
        return self.null_velocity() / self._bound_env().settings.nu_max
