"""The layouts the compiled loop shares: the loop's settings vector and the twin's records.

Each layout is written here once: the loop's settings (:data:`LOOP_FIELDS`, read in compiled code by
the ``L_*`` indices), the twin's state and task records (:data:`STATE_DTYPE`, :data:`TASK_DTYPE`),
what a twin step reports (``S_*``) and the rows of a tangent workspace (``D_*``).
"""

from __future__ import annotations

import numpy as np

from envs.settings import PATH_AXES, EnvSettings, torque_limits

#: The loop's settings (:func:`loop_vector`), float64; counts stored as floats.
LOOP_FIELDS = ("control_dt", "agent_dt", "n_ticks", "n_steps", "duration", "k_e", "k_p", "k_v", "nu_max",
               "divergence_error", "success_final_error", "success_max_error", "smooth_eps", "torque_weight",
               "tracking_weight", "failure_penalty", "torque_limit_1", "torque_limit_2", "torque_limit_3", "path_axes",
               "path_margin", "path_final", "path_settle", "path_rate")
# Indices into the settings vector, by name (module-level ints: numba folds them as constants).
L_CONTROL_DT = LOOP_FIELDS.index("control_dt")  # Δt_c [s], one control tick
L_AGENT_DT = LOOP_FIELDS.index("agent_dt")  # [s], one agent step
L_N_TICKS = LOOP_FIELDS.index("n_ticks")  # control ticks per agent step
L_N_STEPS = LOOP_FIELDS.index("n_steps")  # agent steps per episode
L_DURATION = LOOP_FIELDS.index("duration")  # [s], the reference profile's
L_K_E = LOOP_FIELDS.index("k_e")  # [1/s], hand error gain
L_K_P = LOOP_FIELDS.index("k_p")  # [1/s²], joint angle gain
L_K_V = LOOP_FIELDS.index("k_v")  # [1/s], joint rate gain
L_NU_MAX = LOOP_FIELDS.index("nu_max")  # [rad/s], the action's scale
L_DIVERGENCE_ERROR = LOOP_FIELDS.index("divergence_error")  # [m]
L_SUCCESS_FINAL_ERROR = LOOP_FIELDS.index("success_final_error")  # [m]
L_SUCCESS_MAX_ERROR = LOOP_FIELDS.index("success_max_error")  # [m]
L_SMOOTH_EPS = LOOP_FIELDS.index("smooth_eps")  # [N·m]
L_TORQUE_WEIGHT = LOOP_FIELDS.index("torque_weight")
L_TRACKING_WEIGHT = LOOP_FIELDS.index("tracking_weight")
L_FAILURE_PENALTY = LOOP_FIELDS.index("failure_penalty")
L_TORQUE_LIMIT = LOOP_FIELDS.index("torque_limit_1")  # [N·m], joint i's |τᵢ| limit at L_TORQUE_LIMIT + i (inf: none)
L_PATH_AXES = LOOP_FIELDS.index("path_axes")  # the path correction's components: 0 none, 1 along, 2 along and across
L_PATH_MARGIN = LOOP_FIELDS.index("path_margin")  # [m], the bound on |δ| before the settling
L_PATH_FINAL = LOOP_FIELDS.index("path_final")  # [m], the bound on |δ| at t = T
L_PATH_SETTLE = LOOP_FIELDS.index("path_settle")  # [s], the bound shrinks from margin to final over the last settle
L_PATH_RATE = LOOP_FIELDS.index("path_rate")  # [1/s], ż per unit path action
#: ε [N·m] of the smooth |τ| ≈ √(τ² + ε²) − ε that the solver and ``mpc`` minimize.
SMOOTH_EPS = 0.05


def loop_vector(settings: EnvSettings, smooth_eps: float = SMOOTH_EPS) -> np.ndarray:
    """The settings the compiled loop reads [len(LOOP_FIELDS)], in :data:`LOOP_FIELDS` order."""
    values = {name: getattr(settings, name) for name in LOOP_FIELDS if hasattr(settings, name)}
    values.update(n_ticks=settings.n_ticks, n_steps=settings.n_steps, smooth_eps=smooth_eps)
    values.update(zip(LOOP_FIELDS[L_TORQUE_LIMIT:L_TORQUE_LIMIT + 3], torque_limits(settings.torque_limit)))
    values["path_axes"] = PATH_AXES.get(settings.action_mode, 0)
    return np.array([float(values[name]) for name in LOOP_FIELDS])


# The twin's records.
STATE_DTYPE = np.dtype([("q", "f8", (3,)), ("qd", "f8", (3,)), ("q0", "f8"), ("nu", "f8", (3,)), ("step", "i8"),
                        ("torque", "f8"), ("smooth", "f8"), ("max_error", "f8"), ("error", "f8"), ("alive", "?"),
                        ("z", "f8", (2,)), ("zrate", "f8", (2,)), ("excess", "f8")])
"""One closed loop at the start of an agent step, under ideal tracking (q = q_d, q̇ = q̇_d): joint
angles q [rad] and rates qd [rad/s], base attitude q0 [rad], the previous action's ν [rad/s], agent
steps taken, ∫Σ|τ|dt and its smooth stand-in so far [N·m·s], the largest and the last hand error [m],
whether it has not diverged, and the ``path`` mode's correction state z (along, across) [1] and the
previous path action [2] (``envs.kernel.path``; zero in the other modes), and ∫Σ relu(|τᵢ| − limᵢ)² dt of the
torque the control law asked beyond the joints' limits [N²·m²·s] (zero without a limit)."""
TASK_DTYPE = np.dtype([("q_start", "f8", (3,)), ("start", "f8", (2,)), ("delta", "f8", (2,)),
                       ("com", "f8", (2,))])
"""A task: start joint angles [rad], start hand position and target − start [m], and the system's
centre of mass [m] (fixed: the momentum is zero), inertial frame."""
#: What ``twin_step`` reports of one agent step: ∫Σ|τ|dt, its smooth stand-in [N·m·s], the
#: largest and the last hand error [m], and the last tick's τ [3, N·m].
S_TORQUE, S_SMOOTH, S_MAX_ERROR, S_ERROR, S_TAU = 0, 1, 2, 3, 4
S_SIZE = 7
# Rows of a tangent workspace [D_SIZE × lanes]: q, q̇ (= q̇_d), q0, the previous ν, the smooth
# torque, the largest and the last hand error, the path state z and the previous path action, the excess over the
# torque limit.
D_Q, D_QD, D_Q0, D_NU, D_SMOOTH, D_MAX, D_ERR, D_Z, D_ZR, D_EXCESS = 0, 3, 6, 7, 10, 11, 12, 13, 15, 17
D_SIZE = 18
