"""What the robot carries, estimated on-line from the momentum it measures (``controller_model="estimated"``).

With no external force and the system at rest at the start, the total linear momentum stays zero.
The robot's own bodies (the MJCF's, known) and a point mass m_p at the hand share it:

    M_r v_c + m_p v_h = 0,

with M_r the robot's mass, v_c the velocity of the robot's centre of mass and v_h the hand's, both
from the measured base velocity and attitude, joint angles and joint rates through the nominal
chain's lengths (``envs.kernel.chain_model``'s C and B along the absolute link angles θ = P q̄):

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

from envs import compiled

compiled.configure()

import math  # noqa: E402

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

from envs import kernel, rules  # noqa: E402
from envs.kernel import _call_mj_step  # noqa: E402  (MuJoCo's C mj_step, called from compiled code)

#: The estimator's running sums (the module docstring's numerator [kg·m²/s²] and denominator [m²/s²],
#: weighted, and Σ w_i ‖z_i‖² for the standard error), the estimate [kg] and the ticks observed.
ESTIMATE_DTYPE = np.dtype([("num", "f8"), ("den", "f8"), ("zz", "f8"), ("estimate", "f8"), ("samples", "i8")])
#: Velocities the estimator measures per tick: base x, y [m/s], attitude and joint rates [rad/s].
N_VELOCITIES = 6
#: v_res [m/s]: the velocity scale below which a tick's weight stops growing (module docstring); a
#: millionth of the hand's typical 0.1–1 m/s, chosen on validation seeds.
VELOCITY_RESOLUTION = 1e-6
#: σ₀ [kg]: the prior's standard deviation on the payload (module docstring), the scale of what the robot
#: is meant to carry; chosen on validation seeds.
PRIOR_STD = 100.0


@njit(cache=True)
def rate_directions(m, qpos, out) -> None:
    """D^C_j and D^B_j [m, inertial] into ``out`` [2 × 4 × 2]: how the rate of the attitude (j = 0) and of
    joint j moves the chain's centre of mass (row 0) and its hand (row 1), Σ_{k≥j} C_k u_k^⊥ and
    Σ_{k≥j} B_k u_k^⊥ along the absolute link angles of ``qpos`` [6]."""
    theta = qpos[2]
    angles = np.empty(4)
    for k in range(4):
        angles[k] = theta
        if k < 3:
            theta += qpos[3 + k]
    for row in range(2):
        x = y = 0.0
        for k in range(3, -1, -1):
            length = m[22 + k] if row == 0 else m[18 + k]  # C_k, B_k (envs.kernel.MODEL_FIELDS)
            x -= length * math.sin(angles[k])
            y += length * math.cos(angles[k])
            out[row, k, 0], out[row, k, 1] = x, y


@njit(cache=True)
def observe_momentum(nominal, est, qpos, qvel, noise, sigma: float, zx: float, zy: float) -> None:
    """Add one tick's momentum equations to the weighted instrumental least squares ``est`` (an
    :data:`ESTIMATE_DTYPE` array of one) and update its estimate [kg] (the module docstring).

    ``nominal`` is the MJCF robot's chain [MODEL_SIZE] (no payload), ``qpos`` [6] and ``qvel`` [6]
    MuJoCo's state, ``noise`` [6] standard normal draws, each velocity measured as qvel_i (1 + σ noise_i),
    and (zx, zy) [m/s] the instrument, the reference hand velocity at the tick.
    """
    w = np.empty(N_VELOCITIES)
    for i in range(N_VELOCITIES):
        w[i] = qvel[i] * (1.0 + sigma * noise[i])
    D = np.empty((2, 4, 2))
    rate_directions(nominal, qpos, D)
    e = est[0]
    mass, m_hat = nominal[kernel.MODEL_SIZE - 1], e.estimate  # the chain's last constant: its mass M_r
    base2 = w[0] * w[0] + w[1] * w[1]
    cx, cy, hx, hy = w[0], w[1], w[0], w[1]
    spread = (mass + m_hat) * (mass + m_hat) * base2  # the residual's variance over σ²
    for j in range(4):
        r = w[2 + j]
        cx, cy, hx, hy = cx + r * D[0, j, 0], cy + r * D[0, j, 1], hx + r * D[1, j, 0], hy + r * D[1, j, 1]
        gx, gy = mass * D[0, j, 0] + m_hat * D[1, j, 0], mass * D[0, j, 1] + m_hat * D[1, j, 1]
        spread += r * r * (gx * gx + gy * gy)
    floor = mass * VELOCITY_RESOLUTION
    weight = 1.0 / (sigma * sigma * spread + floor * floor)
    e.num -= weight * mass * (zx * cx + zy * cy)
    e.den += weight * (zx * hx + zy * hy)
    e.zz += weight * (zx * zx + zy * zy)
    e.samples += 1
    if e.den > 0.0:
        s2 = 0.5 * e.zz / (e.den * e.den)  # the ratio's variance
        e.estimate = max(0.0, e.num / e.den * PRIOR_STD * PRIOR_STD / (PRIOR_STD * PRIOR_STD + s2))


@njit(cache=True)
def reference_velocity(loop, ctl, tick: int) -> tuple[float, float]:
    """ṗ_ref [m/s] at the end of tick ``tick`` of the controller's step (``ctl`` a CONTROL_DTYPE array of one)."""
    c = ctl[0]
    _, ds = rules.min_jerk(rules.tick_time(c.step, tick, loop[1], loop[0]), loop[4])
    return c.delta[0] * ds, c.delta[1] * ds


@njit(cache=True)
def run_estimating_step(m, loop, ctl, qpos, qvel, ctrl, force, warnings, T, mj_step, model, data, n_substeps: int,
                        step: int, nu, nominal, est, noise, sigma: float) -> bool:
    """``envs.kernel.run_control_step`` with the estimator observing MuJoCo's state at the end of every
    tick (once the tick has been checked finite): :func:`observe_momentum` with ``noise`` [n_ticks × 6] and
    the reference hand velocity at the tick."""
    kernel.begin_control_step(ctl, step, nu, warnings)
    n_ticks = int(loop[2])
    for i in range(n_ticks + 1):
        if not kernel.control_tick(m, loop, ctl, i, qpos, qvel, ctrl, force, warnings, T):
            return False
        if i > 0:
            zx, zy = reference_velocity(loop, ctl, i)
            observe_momentum(nominal, est, qpos, qvel, noise[i - 1], sigma, zx, zy)
        if i < n_ticks:
            for _ in range(n_substeps):
                _call_mj_step(mj_step, model, data)
    return True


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
