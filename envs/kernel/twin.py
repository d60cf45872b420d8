"""The twin's ideal-tracking agent step (numba), with forward-mode tangents of its state.

:func:`twin_step` is the env's tick (``envs.kernel.tick.control_tick``) with the joints on q_d, through
the same control law (``envs.kernel.control``); :func:`_tick_tangents` carries one tick's derivative
along any number of directions (lanes). The records are ``envs.kernel.layout``'s.

Angles [rad], rates [rad/s], lengths [m], times [s], torques [N·m].
"""

from __future__ import annotations

from envs import compiled

compiled.configure()

import math  # noqa: E402

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

from envs import rules  # noqa: E402
from envs.kernel.chain import (T_C, T_DCDW, T_F, T_H, T_HAND, T_J, T_SIZE, along, pinv_tangent,  # noqa: E402
                               rotated_jacobian, terms)
from envs.kernel.control import control_law, desired_hand_velocity, ramp  # noqa: E402
from envs.kernel.layout import (D_ERR, D_EXCESS, D_MAX, D_NU, D_Q, D_Q0, D_QD, D_SIZE, D_SMOOTH, D_Z, D_ZR,  # noqa: E402
                                L_AGENT_DT, L_CONTROL_DT, L_DIVERGENCE_ERROR, L_DURATION, L_K_E, L_K_P, L_K_V,
                                L_N_STEPS, L_N_TICKS, L_PATH_AXES, L_PATH_RATE, L_SMOOTH_EPS, L_TORQUE_LIMIT, S_ERROR,
                                S_MAX_ERROR, S_SMOOTH, S_TAU, S_TORQUE)
from envs.kernel.path import line_direction, path_rates, path_tick  # noqa: E402


@njit(cache=True)
def _tick_tangents(T0, T1, J, P, gram, e, n, frac, a, d, w, tau, r, rot0, hand0, rot1, hand1, com, miss,
                   err: float, max_error: float, k_e: float, dt: float, lim, tan, dnu_new, lanes: int,
                   path_axes: int, path_rate: float, pj0, pj1, raw) -> None:
    """One tick of :func:`twin_step` differentiated along the first ``lanes`` directions of ``tan``, in place.

    ``T0``/``T1`` are the terms with their Jacobian at the tick's start and end; J, P (J*⁺), ``gram`` and
    ``e`` (v_d − J*ν) the control law's; ``n`` ν, ``frac`` the ramp's position, ``a`` q̈_d, ``d`` q̇_d at the
    start, ``w`` at the end, ``tau`` τ and ``r`` √(τ² + ε²); ``rot0``/``rot1`` (cos, sin) of the attitude and
    ``hand0``/``hand1`` the hand at the start and end, ``com`` the system's CoM, ``miss`` p_ref − p at the
    end and ``err`` its norm, ``max_error`` the largest error before this tick; ``lim`` the joints' torque
    limits [3, N·m]: a saturated τᵢ does not move with the state. With ``path_axes`` > 0 (the ``path`` modes) the
    reference's correction moves with the path actions (rows 3, 4 of ``dnu_new``, times ``path_rate``): ``pj0``,
    ``pj1`` are ∂δ/∂z at the tick's start and end (``envs.kernel.path.path_offset``'s four), δ̇ their difference
    quotient. ``raw`` is τ before the saturation: the excess relu(|τᵢ| − limᵢ)² moves with it.
    """
    cos0, sin0 = rot0
    cos1, sin1 = rot1
    hx, hy = hand0
    gx, gy = hand1
    cx, cy = com
    fx, fy = miss
    ex, ey = e
    n1, n2, n3 = n
    a1, a2, a3 = a
    d1, d2, d3 = d
    w1, w2, w3 = w
    half = 0.5 * dt * dt
    H11, H12, H13, H22, H23, H33 = T0[T_H], T0[T_H + 1], T0[T_H + 2], T0[T_H + 3], T0[T_H + 4], T0[T_H + 5]
    F1, F2, F3, G1, G2, G3 = T0[T_F], T0[T_F + 1], T0[T_F + 2], T1[T_F], T1[T_F + 1], T1[T_F + 2]
    for l in range(lanes):
        dq1, dq2, dq3 = tan[D_Q, l], tan[D_Q + 1, l], tan[D_Q + 2, l]
        dd1, dd2, dd3 = tan[D_QD, l], tan[D_QD + 1, l], tan[D_QD + 2, l]
        dq0 = tan[D_Q0, l]
        dn1 = ramp(tan[D_NU, l], dnu_new[0, l], frac)
        dn2 = ramp(tan[D_NU + 1, l], dnu_new[1, l], frac)
        dn3 = ramp(tan[D_NU + 2, l], dnu_new[2, l], frac)
        # terms at the tick's start along (dq, dq̇)
        b = (along(T0, T_J, dq1, dq2, dq3), along(T0, T_J + 1, dq1, dq2, dq3),
             along(T0, T_J + 2, dq1, dq2, dq3), along(T0, T_J + 3, dq1, dq2, dq3),
             along(T0, T_J + 4, dq1, dq2, dq3), along(T0, T_J + 5, dq1, dq2, dq3))
        # R(q0) turns with q0: ∂(R J_b)/∂q0 = (−J_y, J_x)
        dJ = (cos0 * b[0] - sin0 * b[3] - J[3] * dq0, cos0 * b[1] - sin0 * b[4] - J[4] * dq0,
              cos0 * b[2] - sin0 * b[5] - J[5] * dq0, sin0 * b[0] + cos0 * b[3] + J[0] * dq0,
              sin0 * b[1] + cos0 * b[4] + J[1] * dq0, sin0 * b[2] + cos0 * b[5] + J[2] * dq0)
        dhbx, dhby = along(T0, T_HAND, dq1, dq2, dq3), along(T0, T_HAND + 1, dq1, dq2, dq3)
        dhx = cos0 * dhbx - sin0 * dhby - (hy - cy) * dq0
        dhy = sin0 * dhbx + cos0 * dhby + (hx - cx) * dq0
        dex = -k_e * dhx - (dJ[0] * n1 + dJ[1] * n2 + dJ[2] * n3 + J[0] * dn1 + J[1] * dn2 + J[2] * dn3)
        dey = -k_e * dhy - (dJ[3] * n1 + dJ[4] * n2 + dJ[5] * n3 + J[3] * dn1 + J[4] * dn2 + J[5] * dn3)
        if path_axes > 0 and dnu_new.shape[0] >= 5:  # v_d's shift δ̇ + K_e δ along the path actions
            za0, zc0 = tan[D_Z, l], tan[D_Z + 1, l]
            za1 = za0 + path_rate * ramp(tan[D_ZR, l], dnu_new[3, l], frac) * dt
            zc1 = zc0 + (path_rate * ramp(tan[D_ZR + 1, l], dnu_new[4, l], frac) * dt if path_axes > 1 else 0.0)
            ox, oy = pj0[0] * za0 + pj0[1] * zc0, pj0[2] * za0 + pj0[3] * zc0
            dex += (pj1[0] * za1 + pj1[1] * zc1 - ox) / dt + k_e * ox
            dey += (pj1[2] * za1 + pj1[3] * zc1 - oy) / dt + k_e * oy
            tan[D_Z, l], tan[D_Z + 1, l] = za1, zc1
        dP = pinv_tangent(J, dJ, gram)
        dw1 = dP[0] * ex + P[0] * dex + dP[1] * ey + P[1] * dey + dn1
        dw2 = dP[2] * ex + P[2] * dex + dP[3] * ey + P[3] * dey + dn2
        dw3 = dP[4] * ex + P[4] * dex + dP[5] * ey + P[5] * dey + dn3
        da1, da2, da3 = (dw1 - dd1) / dt, (dw2 - dd2) / dt, (dw3 - dd3) / dt
        dH = (along(T0, T_H, dq1, dq2, dq3), along(T0, T_H + 1, dq1, dq2, dq3),
              along(T0, T_H + 2, dq1, dq2, dq3), along(T0, T_H + 3, dq1, dq2, dq3),
              along(T0, T_H + 4, dq1, dq2, dq3), along(T0, T_H + 5, dq1, dq2, dq3))
        dc = (along(T0, T_C, dq1, dq2, dq3)
              + T0[T_DCDW] * dd1 + T0[T_DCDW + 3] * dd2 + T0[T_DCDW + 6] * dd3,
              along(T0, T_C + 1, dq1, dq2, dq3)
              + T0[T_DCDW + 1] * dd1 + T0[T_DCDW + 4] * dd2 + T0[T_DCDW + 7] * dd3,
              along(T0, T_C + 2, dq1, dq2, dq3)
              + T0[T_DCDW + 2] * dd1 + T0[T_DCDW + 5] * dd2 + T0[T_DCDW + 8] * dd3)
        dt1 = dH[0] * a1 + dH[1] * a2 + dH[2] * a3 + H11 * da1 + H12 * da2 + H13 * da3 + dc[0]
        dt2 = dH[1] * a1 + dH[3] * a2 + dH[4] * a3 + H12 * da1 + H22 * da2 + H23 * da3 + dc[1]
        dt3 = dH[2] * a1 + dH[4] * a2 + dH[5] * a3 + H13 * da1 + H23 * da2 + H33 * da3 + dc[2]
        if abs(raw[0]) > lim[0]:  # the excess over the limit moves with τ before the saturation
            tan[D_EXCESS, l] += 2.0 * (abs(raw[0]) - lim[0]) * (1.0 if raw[0] > 0.0 else -1.0) * dt1 * dt
        if abs(raw[1]) > lim[1]:
            tan[D_EXCESS, l] += 2.0 * (abs(raw[1]) - lim[1]) * (1.0 if raw[1] > 0.0 else -1.0) * dt2 * dt
        if abs(raw[2]) > lim[2]:
            tan[D_EXCESS, l] += 2.0 * (abs(raw[2]) - lim[2]) * (1.0 if raw[2] > 0.0 else -1.0) * dt3 * dt
        if abs(tau[0]) >= lim[0]:
            dt1 = 0.0
        if abs(tau[1]) >= lim[1]:
            dt2 = 0.0
        if abs(tau[2]) >= lim[2]:
            dt3 = 0.0
        tan[D_SMOOTH, l] += (tau[0] * dt1 / r[0] + tau[1] * dt2 / r[1] + tau[2] * dt3 / r[2]) * dt
        du1, du2, du3 = dq1 + dd1 * dt + da1 * half, dq2 + dd2 * dt + da2 * half, dq3 + dd3 * dt + da3 * half
        dG1, dG2, dG3 = along(T1, T_F, du1, du2, du3), along(T1, T_F + 1, du1, du2, du3), along(
            T1, T_F + 2, du1, du2, du3)
        dF1, dF2, dF3 = along(T0, T_F, dq1, dq2, dq3), along(T0, T_F + 1, dq1, dq2, dq3), along(
            T0, T_F + 2, dq1, dq2, dq3)
        dv0 = dq0 + 0.5 * dt * (dF1 * d1 + dF2 * d2 + dF3 * d3 + F1 * dd1 + F2 * dd2 + F3 * dd3
                                + dG1 * w1 + dG2 * w2 + dG3 * w3 + G1 * dw1 + G2 * dw2 + G3 * dw3)
        dgbx, dgby = along(T1, T_HAND, du1, du2, du3), along(T1, T_HAND + 1, du1, du2, du3)
        dgx = cos1 * dgbx - sin1 * dgby - (gy - cy) * dv0
        dgy = sin1 * dgbx + cos1 * dgby + (gx - cx) * dv0
        derr = -(fx * dgx + fy * dgy) / err if err > 0.0 else 0.0
        if err > max_error:
            tan[D_MAX, l] = derr
        tan[D_ERR, l] = derr
        tan[D_Q, l], tan[D_Q + 1, l], tan[D_Q + 2, l] = du1, du2, du3
        tan[D_QD, l], tan[D_QD + 1, l], tan[D_QD + 2, l] = dw1, dw2, dw3
        tan[D_Q0, l] = dv0


@njit(cache=True)
def twin_step(m, loop, task, st, nu_new, T0, T1, out, tan, dnu_new, lanes: int) -> None:
    """One agent step of the twin's closed loop for one row (ideal tracking), in place.

    The env's tick with the joints on q_d: the control law (``envs.kernel.control.control_law``) at
    q = q_d, q̇ = q̇_d, so u = q̈_d and τ = H* q̈_d + c* (eq. 24), and the base attitude follows momentum,
    q̇0 = F q̇ (eq. 16, trapezoidal over the tick). Everything else is the env's: the ν ramp, v_d, the
    exact integral of q̇_d, the divergence rule. A diverged row keeps its last finite state.

    Under a torque limit τ saturates as the env's (``control_law``) and the twin counts the saturated τ (and, in
    ``st.excess``, ∫Σ relu(|τᵢ| − limᵢ)² dt of the torque asked beyond the limit), but
    its joints stay on q_d: a saturated plant lags q_d, which the twin does not model, so where τ saturates
    the twin's torque is not MuJoCo's (``tests/test_torque_limit.py`` measures how far).

    Args:
        m, loop: the chain's constants and the loop's settings.
        task: a ``TASK_DTYPE`` record; st: a ``STATE_DTYPE`` record, advanced in place.
        nu_new: [3] this step's ν [rad/s] (the env action × ν_max, clipped); in the ``path`` modes [5], with the
            path action (clipped, along and across; the second unused in ``path_along``).
        T0: [T_SIZE] the terms at the row's (q, q̇), with their Jacobian when ``lanes`` > 0; on
            return, the terms at the new state. T1: [T_SIZE] scratch.
        out: [S_SIZE] what the step did (``S_*``).
        tan, dnu_new, lanes: forward-mode tangents: ``tan`` [D_SIZE × P] (``D_*`` rows) of the state,
            advanced in place, and ``dnu_new`` [3 × P] (path modes: [5 × P]) of ``nu_new``; the first ``lanes`` of them are
            propagated (:func:`_tick_tangents`; the others stay as they are: zero, for directions that
            have not yet acted). With P > 0 the terms carry their Jacobian.
    """
    dt, agent_dt, n_ticks, duration = loop[L_CONTROL_DT], loop[L_AGENT_DT], int(loop[L_N_TICKS]), loop[L_DURATION]
    k_e, k_p, k_v, div, eps = loop[L_K_E], loop[L_K_P], loop[L_K_V], loop[L_DIVERGENCE_ERROR], loop[L_SMOOTH_EPS]
    lim = (loop[L_TORQUE_LIMIT], loop[L_TORQUE_LIMIT + 1], loop[L_TORQUE_LIMIT + 2])
    out[S_TORQUE] = out[S_SMOOTH] = out[S_MAX_ERROR] = 0.0
    out[S_ERROR] = st.error
    if not st.alive or st.step >= int(loop[L_N_STEPS]):
        return
    k = st.step
    sx, sy, dx, dy, cx, cy = task.start[0], task.start[1], task.delta[0], task.delta[1], task.com[0], task.com[1]
    q1, q2, q3, d1, d2, d3, q0 = st.q[0], st.q[1], st.q[2], st.qd[0], st.qd[1], st.qd[2], st.q0
    p1, p2, p3, e1, e2, e3 = st.nu[0], st.nu[1], st.nu[2], nu_new[0], nu_new[1], nu_new[2]
    jac = tan.shape[1] > 0
    half = 0.5 * dt * dt
    axes, path_rate = int(loop[L_PATH_AXES]), loop[L_PATH_RATE]
    za = zc = z1 = z2 = z3 = z4 = ux = uy = 0.0
    z_end = (0.0, 0.0)
    pj0 = pj1 = (0.0, 0.0, 0.0, 0.0)
    if axes > 0:  # the path state, the previous and this step's path actions (nu_new[3:5], clipped)
        za, zc, z1, z2 = st.z[0], st.z[1], st.zrate[0], st.zrate[1]
        if nu_new.shape[0] >= 5:  # a caller of the null speed alone commands no correction
            z3, z4 = nu_new[3], nu_new[4]
        ux, uy = line_direction(dx, dy)
    torque = smooth = step_max = excess = 0.0
    limited = lim[0] < math.inf or lim[1] < math.inf or lim[2] < math.inf
    max_error = st.max_error
    error = st.error
    alive = True
    tau = (0.0, 0.0, 0.0)
    for i in range(n_ticks):
        frac = (i + 1.0) / n_ticks
        n1, n2, n3 = ramp(p1, e1, frac), ramp(p2, e2, frac), ramp(p3, e3, frac)
        s, ds = rules.min_jerk(rules.tick_time(k, i, agent_dt, dt), duration)
        s_end, _ = rules.min_jerk(rules.tick_time(k, i + 1, agent_dt, dt), duration)
        cos0, sin0 = math.cos(q0), math.sin(q0)
        J = rotated_jacobian(T0, cos0, sin0)
        hbx, hby = T0[T_HAND], T0[T_HAND + 1]
        hx, hy = cx + cos0 * hbx - sin0 * hby, cy + sin0 * hbx + cos0 * hby
        vdx, vdy = desired_hand_velocity(k_e, sx, sy, dx, dy, s, ds, hx, hy)
        if axes > 0:  # the shifted reference p_ref + δ, ṗ_ref + δ̇ (envs.kernel.path)
            ra, rc = path_rates(loop, z1, z2, z3, z4, frac)
            t_tick = rules.tick_time(k, i, agent_dt, dt)
            offset, rate, z_end, pj0, pj1 = path_tick(loop, t_tick, dt, za, zc, ra, rc, ux, uy)
            vdx, vdy = vdx + rate[0] + k_e * offset[0], vdy + rate[1] + k_e * offset[1]
        w, a, tau, P, gram, e, raw = control_law(T0, J, vdx, vdy, n1, n2, n3, q1, q2, q3, d1, d2, d3, q1, q2, q3, d1, d2,
                                            d3, k_p, k_v, dt, lim[0], lim[1], lim[2])  # joints on q_d: u = q̈_d
        torque += (abs(tau[0]) + abs(tau[1]) + abs(tau[2])) * dt
        if limited:
            for j in range(3):
                over = abs(raw[j]) - lim[j]
                if over > 0.0:
                    excess += over * over * dt
        r = (math.sqrt(tau[0] * tau[0] + eps * eps), math.sqrt(tau[1] * tau[1] + eps * eps),
             math.sqrt(tau[2] * tau[2] + eps * eps))
        smooth += (r[0] + r[1] + r[2] - 3.0 * eps) * dt
        u1, u2, u3 = q1 + d1 * dt + a[0] * half, q2 + d2 * dt + a[1] * half, q3 + d3 * dt + a[2] * half
        terms(m, u1, u2, u3, w[0], w[1], w[2], T1, jac)
        F1, F2, F3, G1, G2, G3 = T0[T_F], T0[T_F + 1], T0[T_F + 2], T1[T_F], T1[T_F + 1], T1[T_F + 2]
        v0 = q0 + 0.5 * dt * (F1 * d1 + F2 * d2 + F3 * d3 + G1 * w[0] + G2 * w[1] + G3 * w[2])  # eq. 16, trapezoid
        cos1, sin1 = math.cos(v0), math.sin(v0)
        gbx, gby = T1[T_HAND], T1[T_HAND + 1]
        gx, gy = cx + cos1 * gbx - sin1 * gby, cy + sin1 * gbx + cos1 * gby
        fx, fy = sx + dx * s_end - gx, sy + dy * s_end - gy
        err = math.sqrt(fx * fx + fy * fy)
        if lanes > 0:
            _tick_tangents(T0, T1, J, P, gram, e, (n1, n2, n3), frac, a, (d1, d2, d3), w, tau, r, (cos0, sin0),
                           (hx, hy), (cos1, sin1), (gx, gy), (cx, cy), (fx, fy), err, max_error, k_e, dt, lim,
                           tan, dnu_new, lanes, axes, path_rate, pj0, pj1, raw)
        error = err
        step_max = max(step_max, err)
        max_error = max(max_error, err)
        if rules.is_diverged(err, div):  # the row keeps its last finite state
            alive = False
            break
        q1, q2, q3, d1, d2, d3, q0 = u1, u2, u3, w[0], w[1], w[2], v0
        if axes > 0:
            za, zc = z_end
        T0[:] = T1[:]
    st.q[0], st.q[1], st.q[2], st.qd[0], st.qd[1], st.qd[2], st.q0 = q1, q2, q3, d1, d2, d3, q0
    st.nu[0], st.nu[1], st.nu[2] = e1, e2, e3
    if axes > 0:
        st.z[0], st.z[1], st.zrate[0], st.zrate[1] = za, zc, z3, z4
        for l in range(lanes if dnu_new.shape[0] >= 5 else 0):
            tan[D_ZR, l], tan[D_ZR + 1, l] = dnu_new[3, l], dnu_new[4, l]
    st.step = k + 1
    st.torque += torque
    st.smooth += smooth
    st.excess += excess
    st.max_error = max_error
    st.error = error
    st.alive = alive
    for l in range(lanes):
        tan[D_NU, l], tan[D_NU + 1, l], tan[D_NU + 2, l] = dnu_new[0, l], dnu_new[1, l], dnu_new[2, l]
    out[S_TORQUE], out[S_SMOOTH], out[S_MAX_ERROR], out[S_ERROR] = torque, smooth, step_max, error
    out[S_TAU], out[S_TAU + 1], out[S_TAU + 2] = tau[0], tau[1], tau[2]


@njit(cache=True)
def state_terms(m, st, T, jacobian: bool) -> None:
    """The terms (with their Jacobian) at a twin state's (q, q̇) into ``T``."""
    terms(m, st.q[0], st.q[1], st.q[2], st.qd[0], st.qd[1], st.qd[2], T, jacobian)


@njit(cache=True)
def is_done(loop, st) -> bool:
    """The row's episode has ended: time is up or it diverged."""
    return st.step >= int(loop[L_N_STEPS]) or not st.alive


@njit(cache=True)
def twin_hand(task, st, T) -> tuple[float, float]:
    """The twin's hand [m], inertial frame: the system's CoM plus R(q0) times the base frame's (``T``)."""
    cos0, sin0 = math.cos(st.q0), math.sin(st.q0)
    return (task.com[0] + cos0 * T[T_HAND] - sin0 * T[T_HAND + 1],
            task.com[1] + sin0 * T[T_HAND] + cos0 * T[T_HAND + 1])


@njit(cache=True)
def step_rows(m, loop, tasks, states, nu, rows, out) -> None:
    """One agent step of the rows of ``rows`` [B] bool with ν [B × 3] (rad/s); ``out`` [B × S_SIZE]."""
    T0, T1 = np.empty(T_SIZE), np.empty(T_SIZE)
    empty = np.empty((D_SIZE, 0))
    none = np.empty((3, 0))
    for b in range(tasks.shape[0]):
        if rows[b]:
            state_terms(m, states[b], T0, False)
            twin_step(m, loop, tasks[b], states[b], nu[b], T0, T1, out[b], empty, none, 0)


@njit(cache=True)
def twin_desired_hand_velocity(loop, task, st, T) -> tuple[float, float]:
    """v_d = ṗ_ref + K_e (p_ref − p) [m/s] at the start of the row's agent step (``T`` its terms)."""
    s, ds = rules.min_jerk(st.step * loop[L_AGENT_DT], loop[L_DURATION])
    hx, hy = twin_hand(task, st, T)
    return desired_hand_velocity(loop[L_K_E], task.start[0], task.start[1], task.delta[0], task.delta[1], s, ds,
                                 hx, hy)
