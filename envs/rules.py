"""The closed loop's rules, each written once and compiled (numba), for every backend.

The MuJoCo env, the twin and the vector env call these functions; none re-derives them:

* :func:`min_jerk` and :func:`tick_time`: the hand's reference profile and the clock of a tick;
* :func:`damped_gram_inverse`: the damping of J*⁺ near the stretched arm (J*⁺ = J*ᵀ(J*J*ᵀ + μ²I)⁻¹);
* :func:`is_diverged` and :func:`is_success`: how an episode fails and succeeds;
* :func:`reward_terms`: the reward and its terms;
* :func:`write_observation`: the observation's layout and scales (:data:`OBSERVATION`).

The task draw (reference and random tasks) is ``envs.tasks.draw_task``.
"""

from __future__ import annotations

from envs import compiled

compiled.configure()

import math  # noqa: E402

from numba import njit  # noqa: E402

from envs.settings import PATH_AXES  # noqa: E402


# ----------------------------------------------------------------------------- reference
@njit(cache=True)
def min_jerk(t: float, duration: float) -> tuple[float, float]:
    """(s, ds/dt [1/s]) of the minimum-jerk profile s(τ) = 10τ³ − 15τ⁴ + 6τ⁵, τ = t/T, held at 1 past T.

    The hand's reference is p_ref = start + (target − start)·s, ṗ_ref = (target − start)·ds/dt.
    """
    tau = min(max(t / duration, 0.0), 1.0)
    s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau)
    ds = 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / duration
    return s, ds


@njit(cache=True)
def tick_time(step: int, tick: int, agent_dt: float, control_dt: float) -> float:
    """t [s] at the start of control tick ``tick`` (0 … n_ticks) of agent step ``step``."""
    return step * agent_dt + tick * control_dt


# -------------------------------------------------------------------------- damped J*⁺
#: Damped least squares for J*⁺: below ``SINGULAR_SIGMA`` [m/rad] of the smallest singular value σ
#: of J*, J*J*ᵀ gets μ²I with μ² = (1 − σ²/SINGULAR_SIGMA²)·SINGULAR_DAMPING² [m²/rad²]: zero at the
#: threshold (so J*⁺ is continuous), SINGULAR_DAMPING² at the stretched arm. Tasks keep σ above
#: 0.5 m (the reach margin), so normal operation never sees the damping.
SINGULAR_SIGMA = 0.05
SINGULAR_DAMPING = 0.05


@njit(cache=True)
def damped_gram_inverse(a: float, b: float, c: float) -> tuple[float, float, float, float]:
    """(J*J*ᵀ + μ²I)⁻¹ = [[ia, ib], [ib, ic]] and μ² for J*J*ᵀ = [[a, b], [b, c]] [m²/rad²].

    σ_min² = det/λ_max without cancellation; μ² as in the comment above :data:`SINGULAR_SIGMA`.
    """
    det = a * c - b * b
    top = 0.5 * (a + c) + math.sqrt(0.25 * (a - c) * (a - c) + b * b)  # largest eigenvalue
    sigma2 = det / top if top > 0.0 else 0.0
    mu2 = 0.0
    if sigma2 < SINGULAR_SIGMA * SINGULAR_SIGMA:
        mu2 = (1.0 - max(sigma2, 0.0) / (SINGULAR_SIGMA * SINGULAR_SIGMA)) * SINGULAR_DAMPING * SINGULAR_DAMPING
        a, c = a + mu2, c + mu2
        det = a * c - b * b
    return c / det, -b / det, a / det, mu2


# ------------------------------------------------------------------------ episode's end
@njit(cache=True)
def is_diverged(hand_error: float, divergence_error: float) -> bool:
    """A tick's hand error [m] that ends the episode: non-finite, or above ``divergence_error``."""
    return not (hand_error <= divergence_error)  # NaN compares false


@njit(cache=True)
def is_success(ended_in_time: bool, final_error: float, max_error: float, final_limit: float,
               max_limit: float) -> bool:
    """Success: the episode ran to T, the final hand error is below ``final_limit`` [m] and the
    tracking error never exceeded ``max_limit`` [m]."""
    return ended_in_time and final_error < final_limit and max_error <= max_limit


# ------------------------------------------------------------------------------ reward
#: The hand error that costs the tracking weight once [m]: reward_tracking = −w·(e / TRACKING_SCALE)².
TRACKING_SCALE = 0.05


@njit(cache=True)
def reward_terms(torque: float, hand_error: float, diverged: bool, ended: bool, success: bool,
                 torque_weight: float, tracking_weight: float, failure_penalty: float,
                 divergence_error: float) -> tuple[float, float, float, float]:
    """(reward, reward_torque, reward_tracking, reward_failure) of one agent step.

    * reward_torque = −torque_weight · ∫Σ|τᵢ|dt over the step [N·m·s];
    * reward_tracking = −tracking_weight · (e / 5 cm)², e the hand error at the step's end
      (the divergence limit once diverged);
    * reward_failure = −failure_penalty once, when the episode ends unsuccessfully.
    """
    r_torque = -torque_weight * torque
    error = divergence_error if diverged else hand_error
    r_tracking = -tracking_weight * (error / TRACKING_SCALE) ** 2
    r_failure = -failure_penalty if (ended and not success) else 0.0
    return r_torque + r_tracking + r_failure, r_torque, r_tracking, r_failure


# ------------------------------------------------------------------------- observation
#: The observation: (index range, what, scaling), the env docstring's table.
OBSERVATION = (
    ("0–1", "cos q0, sin q0 (base attitude)", "unitless"),
    ("2–4", "cos q1, cos q2, cos q3", "unitless"),
    ("5–7", "sin q1, sin q2, sin q3", "unitless"),
    ("8–10", "q̇1, q̇2, q̇3", "rad/s"),
    ("11", "phase t / T", "unitless, [0, 1]"),
    ("12–13", "hand error p_ref − p", "m / 0.05"),
    ("14–15", "reference velocity ṗ_ref", "m/s × 4"),
    ("16–17", "remaining displacement target − p", "m / 2"),
    ("18–19", "direction of hand motion (unit, the task's line)", "unitless"),
    ("20–21", "sin 2δ, cos 2δ, δ = signed DME axis deviation", "unitless"),
    ("22", "log(λ_max / λ_min) of G (DME anisotropy)", "unitless / 5"),
    ("23–25", "unit null vector n of J* (n ∝ row₁ × row₂)", "unitless"),
    ("26", "null-space speed nᵀq̇", "rad/s"),
    ("27", "∂α/∂s: axis turn per unit null motion, base included", "rad/rad"),
    ("28–30", "previous action", "unitless, [−1, 1]"),
)
OBS_SIZE = 31
#: Observations the ``path`` action modes append (``envs.kernel.path.write_path_observation``): δ/R(t) along and
#: across the line, and the previous path action.
PATH_OBSERVATIONS = 4


def observation_size(action_mode: str) -> int:
    """The env observation's size in ``action_mode`` (an env's, or an agent's of the same name): 31, and
    :data:`PATH_OBSERVATIONS` more in the ``path`` modes."""
    return OBS_SIZE + (PATH_OBSERVATIONS if action_mode in PATH_AXES else 0)

#: Where the unit null vector n starts in the observation (indices 23–25).
OBS_NULL = 23
#: Observations are clipped to ±OBS_BOUND (only reached far past divergence).
OBS_BOUND = 100.0
HAND_ERROR_SCALE = 0.05  # m
REFERENCE_VELOCITY_SCALE = 4.0  # s/m
DISPLACEMENT_SCALE = 2.0  # m
ANISOTROPY_SCALE = 5.0


@njit(cache=True)
def write_observation(out, q0: float, q1: float, q2: float, q3: float, w1: float, w2: float, w3: float,
                      phase: float, err_x: float, err_y: float, vref_x: float, vref_y: float, rem_x: float,
                      rem_y: float, dir_x: float, dir_y: float, delta: float, log_ratio: float, n1: float,
                      n2: float, n3: float, dalpha_ds: float, a1: float, a2: float, a3: float) -> None:
    """Write the 31 observations (:data:`OBSERVATION`) into ``out`` [31], clipped to ±:data:`OBS_BOUND`.

    Angles [rad], rates [rad/s], positions [m], velocities [m/s], inertial frame; ``delta`` is the
    signed DME axis deviation δ [rad], ``log_ratio`` log(λ_max/λ_min), (a1, a2, a3) the previous action.
    """
    values = (math.cos(q0), math.sin(q0), math.cos(q1), math.cos(q2), math.cos(q3), math.sin(q1), math.sin(q2),
              math.sin(q3), w1, w2, w3, phase, err_x / HAND_ERROR_SCALE, err_y / HAND_ERROR_SCALE,
              vref_x * REFERENCE_VELOCITY_SCALE, vref_y * REFERENCE_VELOCITY_SCALE, rem_x / DISPLACEMENT_SCALE,
              rem_y / DISPLACEMENT_SCALE, dir_x, dir_y, math.sin(2.0 * delta), math.cos(2.0 * delta),
              log_ratio / ANISOTROPY_SCALE, n1, n2, n3, n1 * w1 + n2 * w2 + n3 * w3, dalpha_ds, a1, a2, a3)
    for i in range(OBS_SIZE):
        out[i] = min(max(values[i], -OBS_BOUND), OBS_BOUND)
