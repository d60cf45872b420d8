"""The MuJoCo env's control tick (numba), and one agent step of ticks and MuJoCo's own ``mj_step`` in one call.

:func:`control_tick` is the paper's computed-torque loop (§3) on the measured MuJoCo state, through the one
control law (``envs.kernel.control``). :func:`run_control_step` runs an agent step of it; with the payload
estimator's arrays it also feeds the estimator every tick (``envs.kernel.momentum``), the same loop.
:func:`torque_tick` and :func:`run_torque_step` are the ``torque`` action mode's: the agent's joint torque
held over the step's ticks, with the same bookkeeping (torque, hand error, divergence) as the controller's.

Angles [rad], rates [rad/s], lengths [m], times [s], torques [N·m].
"""

from __future__ import annotations

from envs import compiled

compiled.configure()

import math  # noqa: E402

import numpy as np  # noqa: E402
from llvmlite import ir  # noqa: E402
from numba import njit, types  # noqa: E402
from numba.extending import intrinsic  # noqa: E402

from envs import rules  # noqa: E402
from envs.kernel.chain import hand_from_base, rotated_jacobian, terms  # noqa: E402
from envs.kernel.control import control_law, desired_hand_velocity, ramp  # noqa: E402
from envs.kernel.layout import (L_AGENT_DT, L_CONTROL_DT, L_DIVERGENCE_ERROR, L_DURATION, L_K_E, L_K_P,  # noqa: E402
                                L_K_V, L_N_TICKS, L_PATH_AXES, L_TORQUE_LIMIT)
from envs.kernel.path import line_direction, path_rates, path_tick  # noqa: E402
from envs.kernel.momentum import observe_momentum, reference_velocity  # noqa: E402

CONTROL_DTYPE = np.dtype([("q_d", "f8", (3,)), ("qdot_d", "f8", (3,)), ("nu_prev", "f8", (3,)),
                          ("nu_new", "f8", (3,)), ("start", "f8", (2,)), ("delta", "f8", (2,)), ("step", "i8"),
                          ("warnings", "i8"), ("torque", "f8"), ("torque_l2", "f8"), ("max_error", "f8"),
                          ("error", "f8"), ("peak", "f8"), ("saturated", "i8"), ("ticks", "i8"),
                          ("z", "f8", (2,)), ("zrate_prev", "f8", (2,)), ("zrate_new", "f8", (2,)),
                          ("path_v", "f8", (2,))])
"""The MuJoCo env's controller between ticks: the desired joint angles [rad] and rates [rad/s], the ν
[rad/s] the step ramps from and to, the task's line (start, target − start) [m], the agent step,
MuJoCo's warning count at the step's start, and the step's ∫Σ|τ|dt, ∫‖τ‖dt [N·m·s], largest and last
hand error [m], the largest |τᵢ| of its ticks [N·m], how many of its ticks had a joint at its torque limit and how many
ticks MuJoCo integrated; in the ``path`` modes the correction's state z, the path action the step ramps from
and to, and the last tick's δ̇ [m/s] (``envs.kernel.path``)."""


@njit(cache=True)
def begin_control_step(ctl, step: int, nu, warnings) -> None:
    """Start an agent step of the controller ``ctl`` (a :data:`CONTROL_DTYPE` array of one): ν ramps
    from the last action's to ``nu`` [3, rad/s] (in the ``path`` modes ``nu`` [5] also carries the path action,
    clipped, [2]); MuJoCo's warning count and the step's sums restart."""
    c = ctl[0]
    for i in range(3):
        c.nu_prev[i] = c.nu_new[i]
        c.nu_new[i] = nu[i]
    if nu.shape[0] > 3:
        for i in range(2):
            c.zrate_prev[i] = c.zrate_new[i]
            c.zrate_new[i] = nu[3 + i]
    c.step = step
    total = 0
    for i in range(warnings.shape[0]):
        total += warnings[i]
    c.warnings = total
    c.torque = c.torque_l2 = c.max_error = c.peak = 0.0
    c.saturated = c.ticks = 0


@njit(cache=True)
def _account_tick(loop, c, qpos, qvel, force, warnings, error: float) -> bool:
    """The tick MuJoCo just integrated (τ was held over it): its torque (``force`` [3]) into the step's sums,
    its peak |τᵢ| and whether a joint was at its limit (|τᵢ| ≥ limᵢ), and whether it stayed finite, raised no new MuJoCo warning and did not diverge (hand ``error`` [m])."""
    dt = loop[L_CONTROL_DT]
    f1, f2, f3 = force[0], force[1], force[2]
    c.torque += (abs(f1) + abs(f2) + abs(f3)) * dt
    c.torque_l2 += math.sqrt(f1 * f1 + f2 * f2 + f3 * f3) * dt
    c.ticks += 1
    c.peak = max(c.peak, abs(f1), abs(f2), abs(f3))
    if abs(f1) >= loop[L_TORQUE_LIMIT] or abs(f2) >= loop[L_TORQUE_LIMIT + 1] or abs(f3) >= loop[L_TORQUE_LIMIT + 2]:
        c.saturated += 1
    total = 0.0
    for i in range(qpos.shape[0]):
        total += qpos[i]
    for i in range(qvel.shape[0]):
        total += qvel[i]
    new_warnings = 0
    for i in range(warnings.shape[0]):
        new_warnings += warnings[i]
    # MuJoCo answers a NaN/inf/huge state with a warning and a reset to qpos0: both end the episode
    if not math.isfinite(total) or new_warnings != c.warnings:
        return False
    c.error = error
    c.max_error = max(c.max_error, error)
    return not rules.is_diverged(error, loop[L_DIVERGENCE_ERROR])


@njit(cache=True)
def control_tick(m, loop, ctl, tick: int, qpos, qvel, ctrl, force, warnings, T) -> bool:
    """One pass of the paper's computed-torque loop (§3, eqs. 22–29) on the MuJoCo state; False if diverged.

    ``tick`` 1 … n_ticks first accounts for the tick MuJoCo just integrated: the torque it applied
    (``force`` [3], ``data.actuator_force``), a finite state and no new MuJoCo warning, and the hand
    error at the tick's end. ``tick`` 0 … n_ticks − 1 then sets ``ctrl`` [3] for the next tick by the
    control law (``envs.kernel.control.control_law``): v_d = ṗ_ref + K_e (p_ref − p) with the hand p
    from the measured ``qpos`` [6] (in the ``path`` modes p_ref + δ and ṗ_ref + δ̇, ``envs.kernel.path``; the hand
    error accounted stays the one against p_ref), ν ramping to the step's action, J*, H*, c* of the controller's model
    ``m`` at the measured q, q̇ (``qvel`` [6]); q_d is the exact integral of the linear q̇_d.

    ``T`` [T_VALUES] is scratch for the terms.
    """
    dt, agent_dt, n_ticks, duration = loop[L_CONTROL_DT], loop[L_AGENT_DT], int(loop[L_N_TICKS]), loop[L_DURATION]
    c = ctl[0]
    q0, q1, q2, q3 = qpos[2], qpos[3], qpos[4], qpos[5]
    hx, hy = hand_from_base(m, qpos[0], qpos[1], q0, q1, q2, q3)
    s, ds = rules.min_jerk(rules.tick_time(c.step, tick, agent_dt, dt), duration)
    if tick > 0:
        rx, ry = c.start[0] + c.delta[0] * s, c.start[1] + c.delta[1] * s
        if not _account_tick(loop, c, qpos, qvel, force, warnings, math.hypot(rx - hx, ry - hy)):
            return False
    if tick >= n_ticks:
        return True
    terms(m, q1, q2, q3, qvel[3], qvel[4], qvel[5], T, False)
    J = rotated_jacobian(T, math.cos(q0), math.sin(q0))
    vdx, vdy = desired_hand_velocity(loop[L_K_E], c.start[0], c.start[1], c.delta[0], c.delta[1], s, ds, hx, hy)
    frac = (tick + 1.0) / n_ticks
    if loop[L_PATH_AXES] > 0.0:  # the shifted reference p_ref + δ, ṗ_ref + δ̇
        ra, rc = path_rates(loop, c.zrate_prev[0], c.zrate_prev[1], c.zrate_new[0], c.zrate_new[1], frac)
        ux, uy = line_direction(c.delta[0], c.delta[1])
        offset, rate, z, _, _ = path_tick(loop, rules.tick_time(c.step, tick, agent_dt, dt), dt, c.z[0], c.z[1], ra, rc,
                                    ux, uy)
        vdx, vdy = vdx + rate[0] + loop[L_K_E] * offset[0], vdy + rate[1] + loop[L_K_E] * offset[1]
        c.z[0], c.z[1] = z
        c.path_v[0], c.path_v[1] = rate
    n1, n2, n3 = ramp(c.nu_prev[0], c.nu_new[0], frac), ramp(c.nu_prev[1], c.nu_new[1], frac), ramp(
        c.nu_prev[2], c.nu_new[2], frac)
    d1, d2, d3 = c.qdot_d[0], c.qdot_d[1], c.qdot_d[2]
    w, a, tau, _, _, _, _ = control_law(T, J, vdx, vdy, n1, n2, n3, c.q_d[0], c.q_d[1], c.q_d[2], d1, d2, d3, q1, q2,
                                     q3, qvel[3], qvel[4], qvel[5], loop[L_K_P], loop[L_K_V], dt,
                                     loop[L_TORQUE_LIMIT], loop[L_TORQUE_LIMIT + 1], loop[L_TORQUE_LIMIT + 2])
    ctrl[0], ctrl[1], ctrl[2] = tau[0], tau[1], tau[2]
    half = 0.5 * dt * dt
    c.q_d[0] += d1 * dt + a[0] * half  # the exact integral of the linear q̇_d
    c.q_d[1] += d2 * dt + a[1] * half
    c.q_d[2] += d3 * dt + a[2] * half
    c.qdot_d[0], c.qdot_d[1], c.qdot_d[2] = w[0], w[1], w[2]
    return True


@njit(cache=True)
def torque_tick(m, loop, ctl, tick: int, tau, qpos, qvel, ctrl, force, warnings) -> bool:
    """The ``torque`` action mode's tick: ``tick`` 1 … n_ticks accounts for the tick MuJoCo just integrated
    as :func:`control_tick` does (its torque, a finite state, no new warning, the hand error against the
    reference); ``tick`` 0 … n_ticks − 1 sets ``ctrl`` to the agent's ``tau`` [3, N·m] (MuJoCo's actuators
    clamp it to their ``forcerange``, the torque limit). False if diverged."""
    c = ctl[0]
    if tick > 0:
        hx, hy = hand_from_base(m, qpos[0], qpos[1], qpos[2], qpos[3], qpos[4], qpos[5])
        s, _ = rules.min_jerk(rules.tick_time(c.step, tick, loop[L_AGENT_DT], loop[L_CONTROL_DT]), loop[L_DURATION])
        rx, ry = c.start[0] + c.delta[0] * s, c.start[1] + c.delta[1] * s
        if not _account_tick(loop, c, qpos, qvel, force, warnings, math.hypot(rx - hx, ry - hy)):
            return False
    if tick < int(loop[L_N_TICKS]):
        ctrl[0], ctrl[1], ctrl[2] = tau[0], tau[1], tau[2]
    return True


@intrinsic
def _call_mj_step(typingctx, function, model, data):
    """Call ``void mj_step(const mjModel*, mjData*)`` at the address ``function`` on the model and data at
    the addresses ``model``, ``data`` (MuJoCo's own C function; runtime addresses, so the code caches)."""
    sig = types.void(types.intp, types.intp, types.intp)

    def codegen(context, builder, signature, args):
        fn_addr, model_addr, data_addr = args
        ptr = ir.IntType(8).as_pointer()
        fn = builder.inttoptr(fn_addr, ir.FunctionType(ir.VoidType(), [ptr, ptr]).as_pointer())
        builder.call(fn, [builder.inttoptr(model_addr, ptr), builder.inttoptr(data_addr, ptr)])
        return context.get_dummy_value()

    return sig, codegen


@njit(cache=True)
def run_control_step(m, loop, ctl, qpos, qvel, ctrl, force, warnings, T, mj_step, model, data, n_substeps: int,
                     step: int, nu, nominal, est, noise, sigma: float) -> bool:
    """One agent step of :func:`control_tick` and MuJoCo's ``mj_step`` (``n_substeps`` per tick), in one call.

    ``mj_step``, ``model``, ``data`` are the addresses of MuJoCo's ``mj_step`` and of the ``mjModel`` and
    ``mjData`` that ``qpos`` … ``warnings`` view; the same as ``envs.controller``'s Python loop of
    ``control_tick`` and ``mujoco.mj_step``, without a Python call per tick. False if diverged.

    With ``noise`` [n_ticks × 6] (not [0 × 6]) the payload estimator ``est`` (``ESTIMATE_DTYPE``, of the
    nominal chain ``nominal``, velocity noise ``sigma``) observes MuJoCo's state at the end of every tick,
    once the tick has been checked finite (``envs.kernel.momentum.observe_momentum``, the reference hand
    velocity its instrument).
    """
    begin_control_step(ctl, step, nu, warnings)
    n_ticks = int(loop[L_N_TICKS])
    estimating = noise.shape[0] > 0
    for i in range(n_ticks + 1):
        if not control_tick(m, loop, ctl, i, qpos, qvel, ctrl, force, warnings, T):
            return False
        if estimating and i > 0:
            zx, zy = reference_velocity(loop, ctl, i)
            observe_momentum(nominal, est, qpos, qvel, noise[i - 1], sigma, zx, zy)
        if i < n_ticks:
            for _ in range(n_substeps):
                _call_mj_step(mj_step, model, data)
    return True


@njit(cache=True)
def run_torque_step(m, loop, ctl, qpos, qvel, ctrl, force, warnings, mj_step, model, data, n_substeps: int,
                    step: int, tau) -> bool:
    """One agent step of the ``torque`` action mode: ``tau`` [3, N·m] held over the step's ticks
    (:func:`torque_tick`) and MuJoCo's ``mj_step`` (``n_substeps`` per tick), in one call; addresses as in
    :func:`run_control_step`. The controller's desired trajectory is not advanced. False if diverged."""
    begin_control_step(ctl, step, ctl[0].nu_new, warnings)
    n_ticks = int(loop[L_N_TICKS])
    for i in range(n_ticks + 1):
        if not torque_tick(m, loop, ctl, i, tau, qpos, qvel, ctrl, force, warnings):
            return False
        if i < n_ticks:
            for _ in range(n_substeps):
                _call_mj_step(mj_step, model, data)
    return True
