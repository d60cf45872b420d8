"""The env's observation, action rule and agent step on the twin, batched (numba): what the vector env and
the Gymnasium env read, all from the one definition in ``envs.rules``.

:func:`observe` writes the 31 observations of one state (the MuJoCo env's through :func:`env_observe`,
the twin's through :func:`observe_rows`); :func:`vector_step` is one agent step of B twin rows with the
env's action semantics, reward terms, episode end and success; :func:`record_profiles` replays profiles
and records the observations along them.
"""

from __future__ import annotations

from envs import compiled

compiled.configure()

import math  # noqa: E402

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

from envs import dme, rules  # noqa: E402
from envs.kernel.chain import T_SIZE, hand_from_base, null_vector, terms  # noqa: E402
from envs.kernel.control import desired_hand_velocity  # noqa: E402
from envs.kernel.dme import E_ALPHA, E_H, E_LAM_MAX, E_LAM_MIN, E_SIZE, dme_sensitivity  # noqa: E402
from envs.kernel.layout import (D_SIZE, L_AGENT_DT, L_DIVERGENCE_ERROR, L_DURATION, L_FAILURE_PENALTY,  # noqa: E402
                                L_K_E, L_N_STEPS, L_NU_MAX, L_SUCCESS_FINAL_ERROR, L_SUCCESS_MAX_ERROR,
                                L_TORQUE_WEIGHT, L_TRACKING_WEIGHT, S_ERROR, S_MAX_ERROR, S_SIZE, S_TAU, S_TORQUE)
from envs.kernel.objective import null_speed_action  # noqa: E402
from envs.kernel.path import write_path_observation  # noqa: E402
from envs.rules import OBS_SIZE  # noqa: E402
from envs.kernel.twin import is_done, state_terms, twin_hand, twin_step  # noqa: E402


@njit(cache=True)
def observe(m, loop, task, q0, q1, q2, q3, w1, w2, w3, hx, hy, step, prev, T, E, obs) -> float:
    """The env's 31 observations (``rules.write_observation``) of one state into ``obs``; returns |δ| [rad].

    The state: attitude and joints q0 … q3 [rad], joint rates w [rad/s] (MuJoCo's, or the twin's q̇_d),
    the hand (hx, hy) [m], the agent step and the previous action [3]; ``task`` a :data:`TASK_DTYPE`
    record. ``T`` [T_SIZE] and ``E`` [E_SIZE] are filled with the terms and the DME sensitivity.
    """
    agent_dt, duration = loop[L_AGENT_DT], loop[L_DURATION]
    t = step * agent_dt
    s, ds = rules.min_jerk(t, duration)
    sx, sy, dx, dy = task.start[0], task.start[1], task.delta[0], task.delta[1]
    length = math.sqrt(dx * dx + dy * dy)
    ux, uy = dx / length, dy / length
    terms(m, q1, q2, q3, w1, w2, w3, T, True)
    dme_sensitivity(T, q0, dme.GAP_DAMPING, E)
    n1, n2, n3, _ = null_vector(T)
    delta = dme.signed_deviation(E[E_ALPHA], ux, uy)
    ratio = max(E[E_LAM_MAX], 1e-300) / max(E[E_LAM_MIN], 1e-300)
    rules.write_observation(obs, q0, q1, q2, q3, w1, w2, w3, t / duration, sx + dx * s - hx, sy + dy * s - hy,
                            dx * ds, dy * ds, sx + dx - hx, sy + dy - hy, ux, uy, delta, math.log(ratio), n1, n2, n3,
                            E[E_H] * n1 + E[E_H + 1] * n2 + E[E_H + 2] * n3, prev[0], prev[1], prev[2])
    return abs(delta)


#: Columns of :func:`vector_step`'s per-row info: the step's ∫Σ|τ|dt [N·m·s], the hand error at its end
#: and the largest over its ticks [m], |δ| [rad], the last tick's τ [3, N·m], whether the action was
#: clipped, diverged, succeeded, and the reward's three terms.
V_TORQUE, V_ERROR, V_MAX_ERROR, V_DEVIATION, V_TAU, V_CLIPPED, V_DIVERGED, V_SUCCESS, V_REWARDS = 0, 1, 2, 3, 4, 7, 8, 9, 10
V_SIZE = 13


@njit(cache=True)
def observe_rows(m, loop, tasks, states, prev_actions, obs, deviation) -> None:
    """The 31 observations [B × 31] and |δ| [B] of B twin states (zeros and NaN once diverged); with ``obs``
    [B × 35] the ``path`` modes' four after them (``envs.kernel.path.write_path_observation``)."""
    T, E = np.empty(T_SIZE), np.empty(E_SIZE)
    for b in range(tasks.shape[0]):
        st = states[b]
        if not st.alive:
            obs[b, :] = 0.0
            deviation[b] = math.nan
            continue
        terms(m, st.q[0], st.q[1], st.q[2], st.qd[0], st.qd[1], st.qd[2], T, False)
        hx, hy = twin_hand(tasks[b], st, T)
        deviation[b] = observe(m, loop, tasks[b], st.q0, st.q[0], st.q[1], st.q[2], st.qd[0], st.qd[1], st.qd[2],
                               hx, hy, st.step, prev_actions[b], T, E, obs[b])
        if obs.shape[1] > OBS_SIZE:
            write_path_observation(obs[b], st.z[0], st.z[1], st.zrate[0], st.zrate[1])


@njit(cache=True)
def vector_step(m, loop, tasks, states, actions, rows, prev_actions, obs, reward, terminated, truncated, info) -> None:
    """One agent step of the env on the twin for the rows of ``rows`` [B] bool: the env's action
    semantics (``actions`` [B × 3] clipped to [−1, 1], ν = ν_max × action; in the ``path`` modes [B × 3 + axes]
    with the path action after ν), reward terms, episode end, success and observation, all from the one
    definition in ``envs.rules``.

    Writes ``prev_actions`` [B × 3] (the clipped null actions), ``obs`` [B × 31] ([B × 35] in the ``path``
    modes), ``reward``, ``terminated``,
    ``truncated`` [B] and ``info`` [B × V_SIZE] (``V_*`` columns) of the stepped rows; the others keep
    their state and get reward 0.
    """
    nu_max, n_steps = loop[L_NU_MAX], int(loop[L_N_STEPS])
    div, final_limit, max_limit = loop[L_DIVERGENCE_ERROR], loop[L_SUCCESS_FINAL_ERROR], loop[L_SUCCESS_MAX_ERROR]
    torque_w, tracking_w, failure = loop[L_TORQUE_WEIGHT], loop[L_TRACKING_WEIGHT], loop[L_FAILURE_PENALTY]
    T0, T1, out, E = np.empty(T_SIZE), np.empty(T_SIZE), np.empty(S_SIZE), np.empty(E_SIZE)
    nu = np.zeros(5)
    empty = np.empty((D_SIZE, 0))
    none = np.empty((3, 0))
    for b in range(tasks.shape[0]):
        reward[b] = 0.0
        terminated[b] = truncated[b] = False
        if not rows[b]:
            continue
        st, task = states[b], tasks[b]
        clipped = False
        for i in range(actions.shape[1]):
            a = min(max(actions[b, i], -1.0), 1.0)
            clipped = clipped or a != actions[b, i]
            if i < 3:
                prev_actions[b, i] = a
                nu[i] = nu_max * a
            else:
                nu[i] = a  # the path action
        state_terms(m, st, T0, False)
        twin_step(m, loop, task, st, nu, T0, T1, out, empty, none, 0)
        diverged = not st.alive
        ended = diverged or st.step >= n_steps
        error = math.nan if diverged else out[S_ERROR]
        success = rules.is_success(ended and not diverged, error, st.max_error, final_limit, max_limit)
        r, r_torque, r_tracking, r_failure = rules.reward_terms(out[S_TORQUE], error, diverged, ended, success,
                                                                torque_w, tracking_w, failure, div)
        reward[b] = r
        terminated[b] = diverged
        truncated[b] = ended and not diverged
        if diverged:
            obs[b, :] = 0.0
            info[b, V_DEVIATION] = math.nan
        else:
            hx, hy = twin_hand(task, st, T0)
            info[b, V_DEVIATION] = observe(m, loop, task, st.q0, st.q[0], st.q[1], st.q[2], st.qd[0], st.qd[1],
                                           st.qd[2], hx, hy, st.step, prev_actions[b], T1, E, obs[b])
            if obs.shape[1] > OBS_SIZE:
                write_path_observation(obs[b], st.z[0], st.z[1], st.zrate[0], st.zrate[1])
        info[b, V_TORQUE], info[b, V_ERROR], info[b, V_MAX_ERROR] = out[S_TORQUE], error, out[S_MAX_ERROR]
        info[b, V_TAU], info[b, V_TAU + 1], info[b, V_TAU + 2] = out[S_TAU], out[S_TAU + 1], out[S_TAU + 2]
        info[b, V_CLIPPED] = 1.0 if clipped else 0.0
        info[b, V_DIVERGED] = 1.0 if diverged else 0.0
        info[b, V_SUCCESS] = 1.0 if success else 0.0
        info[b, V_REWARDS], info[b, V_REWARDS + 1], info[b, V_REWARDS + 2] = r_torque, r_tracking, r_failure


@njit(cache=True)
def record_profiles(m, loop, tasks, states, speeds, observations) -> None:
    """:func:`rollout_profiles`, recording the env's observations [B × n_steps × 31] at the start of
    every agent step (zeros after a row's end); the previous action is the last step's ν / ν_max."""
    T0, T1, T, E, out = np.empty(T_SIZE), np.empty(T_SIZE), np.empty(T_SIZE), np.empty(E_SIZE), np.empty(S_SIZE)
    nu = np.empty(3)
    prev = np.empty(3)
    empty = np.empty((D_SIZE, 0))
    none = np.empty((3, 0))
    nu_max = loop[L_NU_MAX]
    for b in range(tasks.shape[0]):
        st, task = states[b], tasks[b]
        state_terms(m, st, T0, False)
        while not is_done(loop, st):
            hx, hy = twin_hand(task, st, T0)
            for i in range(3):
                prev[i] = st.nu[i] / nu_max
            observe(m, loop, task, st.q0, st.q[0], st.q[1], st.q[2], st.qd[0], st.qd[1], st.qd[2], hx, hy, st.step,
                    prev, T, E, observations[b, st.step])
            null_speed_action(loop, T0, speeds[b, st.step], nu)
            twin_step(m, loop, task, st, nu, T0, T1, out, empty, none, 0)


@njit(cache=True)
def checked_action(action, nu_max: float, nu, clipped) -> int:
    """The env's action rule for one action [len(clipped)]: the clipped action clip(action, −1, 1) into ``clipped``
    and ν = ν_max · its first 3 into ``nu`` (the ``path`` modes' path action follows them); returns 1 if it was
    clipped, 0 if not, −1 if it is not finite."""
    was_clipped = 0
    for i in range(clipped.shape[0]):
        a = float(action[i])
        if not math.isfinite(a):
            return -1
        c = min(max(a, -1.0), 1.0)
        if c != a:
            was_clipped = 1
        clipped[i] = c
        if i < 3:
            nu[i] = nu_max * c
    return was_clipped


@njit(cache=True)
def env_desired_hand_velocity(m, loop, task, qpos, step: int) -> tuple[float, float]:
    """v_d = ṗ_ref + K_e (p_ref − p) [m/s] of the MuJoCo env at agent step ``step``, the hand p from ``qpos``."""
    s, ds = rules.min_jerk(step * loop[L_AGENT_DT], loop[L_DURATION])
    hx, hy = hand_from_base(m, qpos[0], qpos[1], qpos[2], qpos[3], qpos[4], qpos[5])
    return desired_hand_velocity(loop[L_K_E], task.start[0], task.start[1], task.delta[0], task.delta[1], s, ds,
                                 hx, hy)


@njit(cache=True)
def env_observe(m, loop, tasks, qpos, qvel, step: int, prev, T, E, obs) -> float:
    """:func:`observe` of the MuJoCo env's state (``qpos`` [6], ``qvel`` [6], ``tasks`` a TASK_DTYPE array of
    one); the hand by the kernel's kinematics from qpos (MuJoCo's site, to rounding). Returns |δ|."""
    hx, hy = hand_from_base(m, qpos[0], qpos[1], qpos[2], qpos[3], qpos[4], qpos[5])
    return observe(m, loop, tasks[0], qpos[2], qpos[3], qpos[4], qpos[5], qvel[3], qvel[4], qvel[5], hx, hy, step,
                   prev, T, E, obs)


