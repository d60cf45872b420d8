"""What the robot carries, estimated on-line from the momentum it measures (``controller_model="estimated"``).

With no external force and the system at rest at the start, the total linear momentum stays zero.
The robot's own bodies (the MJCF's, known) and a point mass m_p at the hand share it:

    M_r v_c + m_p v_h = 0,

with M_r the robot's mass, v_c the velocity of the robot's centre of mass and v_h the hand's, both
from the measured base velocity and attitude, joint angles and joint rates through the nominal
chain's lengths (``envs.kernel.chain.chain_model``'s C and B along the absolute link angles θ = P q̄):

    v_c = v_b + Σ_k C_k θ̇_k u_k^⊥,   v_h = v_b + Σ_k B_k θ̇_k u_k^⊥.

These are the two slide rows of the system's momentum M(q̃) q̃̇ = 0 with the loaded plant's mass
matrix M = M_nom + m_p J_hᵀJ_h (M_nom,b q̃̇ = M_r v_c and J_h,b = [I 0] on the slides). Each control
tick i gives these two equations in the one unknown m_p. The estimate is their weighted least
squares with an instrument, the reference hand velocity z_i = ṗ_ref(t_i) (known to the controller,
free of sensor noise, and what the hand follows):

    m̂_p = max(0, −M_r Σ_i w_i z_i·v_c,i / Σ_i w_i z_i·v_h,i)   (0 while the sum below is ≤ 0),

exact (to rounding) from the first tick the hand moves when the velocities are exact and the robot
is the MJCF's. The attitude row (the angular momentum) holds the same unknown and would need the
bodies' inertias too; the linear rows suffice.

**Sensor noise.** With ``velocity_noise`` σ the estimator measures every base and joint velocity
as q̇̃_i (1 + σ ε_i), ε_i ~ N(0, 1) independent per velocity and tick, drawn from the episode's
generator (the controller's own loop reads MuJoCo's velocities). v_c and v_h are computed from the
same noisy rates, so plain least squares (z = v_h) has noise in its regressor and is biased towards
zero where the hand is slow and the joints are not (null-space motion); the instrument z is
independent of the noise, so both sums are unbiased. The weight w_i is the inverse variance of the
tick's residual M_r δv_c + m̂_p δv_h at the current estimate: with v = v_b + Σ_j q̇̃_j D_j
(D^C_j = Σ_{k≥j} C_k u_k^⊥, D^B_j likewise, j over the attitude and the joints),

    1/w_i = σ² ((M_r + m̂_p)² ‖q̇̃_b‖² + Σ_j q̇̃_j² ‖M_r D^C_j + m̂_p D^B_j‖²) + (M_r v_res)²,

so that a tick of fast null-space motion and a slow hand (much noise, little signal) counts little;
v_res (:data:`VELOCITY_RESOLUTION`) stops a tick at rest (velocities at rounding level) from
outweighing the others. With these weights z_i·(residual) has variance about ‖z_i‖²/(2 w_i), so the
ratio's standard error is about s = √(Σ w_i ‖z_i‖² / 2) / Σ w_i z_i·v_h,i (``PayloadEstimator.std``).

**Before the hand has moved much** the ratio can be anything (a tick of fast null-space motion and
a hand at rest gives a denominator near zero, and a controller built on a 10⁵ kg payload diverges).
The estimate is therefore the ratio shrunk towards no payload by a Gaussian prior of standard
deviation σ₀ (:data:`PRIOR_STD`): m̂_p = max(0, ratio · σ₀² / (σ₀² + s²)), the posterior mean, so
the estimate moves only as fast as the measurements say something (s ≪ σ₀ within the first tenth
of a second of pinv's motion, from where the shrinkage is below 10⁻⁴).

With perturbed body masses (``mass_ratio_range``) the estimate is the point mass at the hand that
best explains the momentum the nominal robot cannot: an effective payload, not the true one.
"""

from __future__ import annotations

import math

import numpy as np

from envs.kernel.momentum import (ESTIMATE_DTYPE, N_VELOCITIES, PRIOR_STD, VELOCITY_RESOLUTION,  # noqa: F401
                                  observe_momentum, rate_directions, reference_velocity)


class PayloadEstimator:
    """One episode's least-squares estimate of the payload (the module docstring), fed every tick.

    Args:
        nominal: the MJCF robot's chain constants [MODEL_SIZE] (``envs.dynamics.chain_constants``, no payload).
        velocity_noise: σ, the relative std of the noise on the velocities it measures.
    """

    def __init__(self, nominal: np.ndarray, velocity_noise: float = 0.0) -> None:
        self.nominal = np.array(nominal, dtype=float)
        self.sigma = float(velocity_noise)
        self.state = np.zeros(1, dtype=ESTIMATE_DTYPE)
        self._rng = np.random.default_rng(0)

    def reset(self, rng: np.random.Generator) -> None:
        """Forget what was measured (a new episode); ``rng`` draws the episode's sensor noise."""
        self.state[0] = 0
        self._rng = rng

    @property
    def estimate(self) -> float:
        """The payload estimate [kg] (0 before the hand has moved)."""
        return float(self.state["estimate"][0])

    @property
    def std(self) -> float:
        """The standard error [kg] of the measurements' ratio (the module docstring; inf before the hand has
        moved)."""
        zz, den = float(self.state["zz"][0]), float(self.state["den"][0])
        return math.sqrt(0.5 * zz) / den if den > 0.0 else math.inf

    def noise(self, n_ticks: int) -> np.ndarray:
        """Standard normal draws [n_ticks × 6] for the velocities of an agent step's ticks (zeros without noise)."""
        if self.sigma == 0.0:
            return np.zeros((n_ticks, N_VELOCITIES))
        return self._rng.standard_normal((n_ticks, N_VELOCITIES))

    def observe(self, qpos: np.ndarray, qvel: np.ndarray, noise: np.ndarray, reference: tuple[float, float]) -> None:
        """One tick's measurement of MuJoCo's state ``qpos`` [6], ``qvel`` [6] with ``noise`` [6] and the
        reference hand velocity [2, m/s] (:func:`observe_momentum`)."""
        observe_momentum(self.nominal, self.state, qpos, qvel, noise, self.sigma, *reference)
