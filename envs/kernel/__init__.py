"""The closed loop's one model, compiled (numba), one job a module.

Everything that models the robot calls this package: the MuJoCo env's controller (``tick``, MuJoCo
integrating the plant), the twin and its vector env (``twin``, ``vector``), the solver and ``mpc``
(``objective``), the observation (``vector``) and the DME policies (``dme``). Every constant comes
from the MJCF (``chain.chain_model``). The policies' laws live in ``policies.compiled``.

* ``layout``     the loop's settings vector (:data:`LOOP_FIELDS`, read by the ``L_*`` indices), the twin's
                 state and task records, what a step reports (``S_*``), the tangent rows (``D_*``)
* ``chain``      J*, H*, c*, F and their Jacobians (``T_*`` offsets, :data:`MODEL_FIELDS`), the hand and the
                 CoM from the base, the damped J*⁺, the null vector, and their tangents
* ``control``    the control law once: v_d, the ν ramp, eq. 22 and eqs. 24–29
* ``tick``       the MuJoCo env's tick and agent step (MuJoCo's ``mj_step`` inside), the estimator's variant
                 included (:data:`CONTROL_DTYPE`)
* ``momentum``   the payload estimator's compiled core (``envs.estimator`` is its wrapper)
* ``path``       the ``path`` modes' reference correction δ, inside the success tube by construction
* ``twin``       the ideal-tracking step, its tangent propagation a function of its own
* ``objective``  a null-speed profile's episode torque and its exact gradient, for the solver and ``mpc``
* ``dme``        the DME sensitivity (eqs. 7–19, ``E_*`` offsets)
* ``vector``     the observation, the env's action rule, the batched agent step (``V_*`` columns)

Shapes in the modules' docstrings; angles [rad], lengths [m], times [s], torques [N·m].
"""

from __future__ import annotations

from envs.kernel.chain import (MODEL_FIELDS, MODEL_SIZE, T_C, T_DCDW, T_F, T_H, T_HAND, T_J, T_SIZE, T_VALUES,
                               chain_model, com_from_base, hand_from_base, null_vector, null_vector_tangent, pinv,
                               pinv_tangent, rotated_jacobian, terms)
from envs.kernel.control import control_law, desired_hand_velocity, ramp
from envs.kernel.dme import E_ALPHA, E_DG, E_G, E_H, E_LAM_MAX, E_LAM_MIN, E_SIZE, dme_sensitivity
from envs.kernel.layout import (D_ERR, D_MAX, D_NU, D_Q, D_Q0, D_QD, D_SIZE, D_SMOOTH, D_Z, D_ZR, LOOP_FIELDS, S_ERROR,
                                S_MAX_ERROR, S_SIZE, S_SMOOTH, S_TAU, S_TORQUE, SMOOTH_EPS, STATE_DTYPE, TASK_DTYPE,
                                loop_vector)
from envs.kernel.path import (line_direction, path_offset, path_radius, path_tick,
                              write_path_observation)
from envs.kernel.objective import (null_speed_action, profile_objective, profile_objectives, rollout_profile,
                                   rollout_profiles)
from envs.kernel.tick import (CONTROL_DTYPE, begin_control_step, control_tick, run_control_step, run_torque_step,
                              torque_tick)
from envs.kernel.twin import is_done, state_terms, step_rows, twin_desired_hand_velocity, twin_hand, twin_step
from envs.kernel.vector import (V_CLIPPED, V_DEVIATION, V_DIVERGED, V_ERROR, V_MAX_ERROR, V_REWARDS, V_SIZE,
                                V_SUCCESS, V_TAU, V_TORQUE, checked_action, env_desired_hand_velocity, env_observe,
                                observe, observe_rows, record_profiles, vector_step)

__all__ = [
    "CONTROL_DTYPE", "D_ERR", "D_MAX", "D_NU", "D_Q", "D_Q0", "D_QD", "D_SIZE", "D_SMOOTH", "E_ALPHA", "E_DG", "E_G",
    "E_H", "E_LAM_MAX", "E_LAM_MIN", "E_SIZE", "LOOP_FIELDS", "MODEL_FIELDS", "MODEL_SIZE", "SMOOTH_EPS",
    "STATE_DTYPE", "S_ERROR", "S_MAX_ERROR", "S_SIZE", "S_SMOOTH", "S_TAU", "S_TORQUE", "TASK_DTYPE", "T_C", "T_DCDW",
    "T_F", "T_H", "T_HAND", "T_J", "T_SIZE", "T_VALUES", "V_CLIPPED", "V_DEVIATION", "V_DIVERGED", "V_ERROR",
    "V_MAX_ERROR", "V_REWARDS", "V_SIZE", "V_SUCCESS", "V_TAU", "V_TORQUE", "begin_control_step", "chain_model",
    "checked_action", "com_from_base", "control_law", "control_tick", "desired_hand_velocity", "dme_sensitivity",
    "env_desired_hand_velocity", "env_observe", "hand_from_base", "is_done", "loop_vector", "null_speed_action",
    "null_vector", "null_vector_tangent", "observe", "observe_rows", "pinv", "pinv_tangent", "profile_objective",
    "profile_objectives", "ramp", "record_profiles", "rollout_profile", "rollout_profiles", "rotated_jacobian",
    "run_control_step", "run_torque_step", "state_terms", "step_rows", "terms", "torque_tick",
    "twin_desired_hand_velocity", "twin_hand", "twin_step",
    "vector_step", "line_direction", "path_offset", "path_radius", "path_tick",
    "write_path_observation", "D_Z", "D_ZR",
]
