"""The policies' compiled cores (numba): the reaction-null-space law, the DME law and its gradient variant,
and a learned actor's forward pass with VecNormalize's scaling, each with its twin rollout.

They read the robot only through the env's kernel (``envs.kernel``: the chain's terms, the DME
sensitivity, the twin's step and observation), so a law is written once here and the MuJoCo env and
the twin both run it. Angles [rad], rates [rad/s], lengths [m], velocities [m/s].
"""

from __future__ import annotations

from envs import compiled

compiled.configure()

import math  # noqa: E402

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

from envs import dme, rules  # noqa: E402
from envs.kernel.chain import T_F, T_SIZE, null_vector, pinv, rotated_jacobian  # noqa: E402
from envs.kernel.dme import E_ALPHA, E_DG, E_G, E_H, E_SIZE  # noqa: E402
from envs.kernel.layout import D_SIZE, L_NU_MAX, S_SIZE  # noqa: E402
from envs.kernel.objective import null_speed_action  # noqa: E402
from envs.kernel.twin import is_done, state_terms, twin_desired_hand_velocity, twin_hand, twin_step  # noqa: E402
from envs.kernel.vector import env_desired_hand_velocity, observe  # noqa: E402


# ------------------------------------------------------------------------- the reaction null space
@njit(cache=True)
def reaction_null_speed(T, q0: float, vdx: float, vdy: float, gain: float, damping: float, max_speed: float) -> float:
    """The reaction-null-space law's null speed s [rad/s]: the base rate q̇0 = F q̇ (eq. 16) of
    q̇ = J*⁺v_d + s·n is zero for s = −F J*⁺v_d / (F n); damped and bounded,

        s = −gain · (F J*⁺ v_d)(F n) / ((F n)² + μ²),   |s| ≤ max_speed,

    with ``T`` the terms at the state, q0 its attitude and v_d [m/s] inertial."""
    cos0, sin0 = math.cos(q0), math.sin(q0)
    J = rotated_jacobian(T, cos0, sin0)
    P, _ = pinv(J[0], J[1], J[2], J[3], J[4], J[5])
    n1, n2, n3, _ = null_vector(T)
    F1, F2, F3 = T[T_F], T[T_F + 1], T[T_F + 2]
    base_rate = (F1 * (P[0] * vdx + P[1] * vdy) + F2 * (P[2] * vdx + P[3] * vdy)
                 + F3 * (P[4] * vdx + P[5] * vdy))  # eq. 16 for q̇ = J*⁺v_d
    f_n = F1 * n1 + F2 * n2 + F3 * n3
    s = -gain * base_rate * f_n / (f_n * f_n + damping * damping)
    return min(max(s, -max_speed), max_speed)


@njit(cache=True)
def rollout_reaction_null_space(m, loop, tasks, states, gain: float, damping: float, max_speed: float,
                                speeds) -> None:
    """Run B rows to their ends under :func:`reaction_null_speed`, in place; ``speeds`` [B × n_steps]
    records each step's s [rad/s] (the env action is s·n/ν_max, clipped, as the policy's)."""
    T0, T1, out = np.empty(T_SIZE), np.empty(T_SIZE), np.empty(S_SIZE)
    nu = np.empty(3)
    empty = np.empty((D_SIZE, 0))
    none = np.empty((3, 0))
    for b in range(tasks.shape[0]):
        st, task = states[b], tasks[b]
        state_terms(m, st, T0, False)
        while not is_done(loop, st):
            vdx, vdy = twin_desired_hand_velocity(loop, task, st, T0)
            s = reaction_null_speed(T0, st.q0, vdx, vdy, gain, damping, max_speed)
            speeds[b, st.step] = s
            null_speed_action(loop, T0, s, nu)
            twin_step(m, loop, task, st, nu, T0, T1, out, empty, none, 0)


# ------------------------------------------------------------------------- the DME laws
@njit(cache=True)
def dme_null_velocity(T, E, q0: float, vdx: float, vdy: float, ux: float, uy: float, gain: float,
                      h_damping: float, out) -> None:
    """The DME law's null-space joint velocity ν [3, rad/s] (eqs. 20–23) into ``out``.

    ν = H̃⁺_μ (φ̇_id − H J*⁺ v_d) with H̃ = H (I − J*⁺J*) (eq. 23) and φ̇_id = α̇_id φ⊥,
    α̇_id = −gain·δ (δ the signed deviation of the major axis from the motion direction (ux, uy)).
    H = φ⊥ hᵀ and I − J*⁺J* = n nᵀ make H̃ = φ⊥ (h·n) nᵀ rank one with singular value |h·n|, so
    H̃⁺_μ = n (h·n)/((h·n)² + μ²) φ⊥ᵀ and ν = n (h·n)(α̇_id − h·J*⁺v_d)/((h·n)² + μ²). ``T`` and ``E``
    are the state's terms (with their Jacobian) and ``envs.kernel.dme.dme_sensitivity``; v_d [m/s], inertial.
    """
    J = rotated_jacobian(T, math.cos(q0), math.sin(q0))
    P, _ = pinv(J[0], J[1], J[2], J[3], J[4], J[5])
    u1, u2, u3 = P[0] * vdx + P[1] * vdy, P[2] * vdx + P[3] * vdy, P[4] * vdx + P[5] * vdy  # J*⁺v_d
    n1, n2, n3, _ = null_vector(T)
    h1, h2, h3 = E[E_H], E[E_H + 1], E[E_H + 2]
    s = h1 * n1 + h2 * n2 + h3 * n3  # the axis turn per unit null motion
    rate = -gain * dme.signed_deviation(E[E_ALPHA], ux, uy)  # α̇_id
    coef = s * (rate - (h1 * u1 + h2 * u2 + h3 * u3)) / (s * s + h_damping * h_damping)  # eq. 22's term
    out[0], out[1], out[2] = coef * n1, coef * n2, coef * n3


@njit(cache=True)
def dme_gradient_velocity(T, E, q0: float, ux: float, uy: float, gain: float, out) -> None:
    """ν = −gain · ∇_q log(dᵀGd) [3, rad/s] into ``out``: descent on the squared torque per unit hand
    acceleration along the motion direction d = (ux, uy), the base's rotation included (∂/∂q_k + F_k ∂/∂q0).
    ``T`` and ``E`` as for :func:`dme_null_velocity`."""
    cos0, sin0 = math.cos(q0), math.sin(q0)
    bx, by = cos0 * ux + sin0 * uy, -sin0 * ux + cos0 * uy  # d in the base frame
    a, b, c = E[E_G], E[E_G + 1], E[E_G + 2]
    cost = max(a * bx * bx + 2.0 * b * bx * by + c * by * by, 1e-300)
    grads = np.empty(4)
    for k in range(4):
        da, db, dc = E[E_DG + 3 * k], E[E_DG + 3 * k + 1], E[E_DG + 3 * k + 2]
        grads[k] = da * bx * bx + 2.0 * db * bx * by + dc * by * by
    for j in range(3):
        out[j] = -gain * (grads[j + 1] + grads[0] * T[T_F + j]) / cost


@njit(cache=True)
def dme_expert_velocity(m, loop, tasks, qpos, step: int, T, E, gain: float, h_damping: float, out) -> None:
    """:func:`dme_null_velocity` at the MuJoCo env's state, v_d and the motion direction from its task."""
    task = tasks[0]
    vdx, vdy = env_desired_hand_velocity(m, loop, task, qpos, step)
    length = math.sqrt(task.delta[0] * task.delta[0] + task.delta[1] * task.delta[1])
    dme_null_velocity(T, E, qpos[2], vdx, vdy, task.delta[0] / length, task.delta[1] / length, gain, h_damping, out)


# ------------------------------------------------------------------------- a learned actor
#: Hidden-layer activations of :func:`rollout_actors`' network (SB3's ``activation_fn``).
ACTIVATION_TANH, ACTIVATION_RELU = 0, 1


@njit(cache=True)
def _actor_mean(weights, biases, activation: int, squash: bool, x, hidden) -> float:
    """The first action of an MLP: hidden layers act(W h + b), a linear head, tanh with ``squash``.

    ``weights``/``biases``: tuples of [out × in] / [out] arrays, the head last; ``x`` the normalized
    input; ``hidden`` [2 × width] scratch. float64 throughout (the torch actor runs float32).
    """
    h = x
    layers = len(weights)
    for layer in range(layers):
        W, bias = weights[layer], biases[layer]
        z = hidden[layer % 2, :W.shape[0]]
        np.dot(W, h, z)
        for i in range(z.shape[0]):
            v = z[i] + bias[i]
            if layer < layers - 1:
                v = math.tanh(v) if activation == ACTIVATION_TANH else max(v, 0.0)
            z[i] = v
        h = z
    return math.tanh(h[0]) if squash else h[0]


@njit(cache=True)
def rollout_actors(m, loop, tasks, states, weights, biases, activation: int, squash: bool, keep, mean, std,
                   clip: float, use_task: bool, speeds) -> None:
    """Run B rows to their ends under a learned actor in the "null_speed" action mode, in place.

    Each agent step: the env's 31 observations (``envs.kernel.vector.observe``, as ``Twin.observe``) cast to float32,
    times ``keep`` [31] (0 where the agent drops one), then with ``use_task`` the task [8] (cos, sin of
    q(0), displacement / 2 m), normalized as VecNormalize does, clip((x − mean)/std, ±clip) (``mean``,
    ``std`` [width of x]); the actor's first output a, s = clip(a, ±1), the env action float32(s·n)
    (n the unit null vector), ν = ν_max clip(action). ``speeds`` [B × n_steps] records the null speed
    of each step's action along n [rad/s], as ``policies.twin_rollout.policy_rollout`` does.
    """
    T0, T1, T, E, out = np.empty(T_SIZE), np.empty(T_SIZE), np.empty(T_SIZE), np.empty(E_SIZE), np.empty(S_SIZE)
    obs, prev, nu = np.empty(rules.OBS_SIZE), np.empty(3), np.empty(3)
    x = np.empty(mean.shape[0])
    width = 1
    for W in weights:
        width = max(width, W.shape[0])
    hidden = np.empty((2, width))
    empty = np.empty((D_SIZE, 0))
    none = np.empty((3, 0))
    nu_max = loop[L_NU_MAX]
    for b in range(tasks.shape[0]):
        st, task = states[b], tasks[b]
        while not is_done(loop, st):
            state_terms(m, st, T0, False)
            hx, hy = twin_hand(task, st, T0)
            for i in range(3):
                prev[i] = st.nu[i] / nu_max
            observe(m, loop, task, st.q0, st.q[0], st.q[1], st.q[2], st.qd[0], st.qd[1], st.qd[2], hx, hy, st.step,
                    prev, T, E, obs)
            for i in range(rules.OBS_SIZE):
                x[i] = np.float32(obs[i]) * keep[i]
            if use_task:
                for i in range(3):
                    x[rules.OBS_SIZE + i] = np.float32(math.cos(task.q_start[i]))
                    x[rules.OBS_SIZE + 3 + i] = np.float32(math.sin(task.q_start[i]))
                x[rules.OBS_SIZE + 6] = np.float32(task.delta[0] / rules.DISPLACEMENT_SCALE)
                x[rules.OBS_SIZE + 7] = np.float32(task.delta[1] / rules.DISPLACEMENT_SCALE)
            for i in range(x.shape[0]):
                x[i] = min(max((x[i] - mean[i]) / std[i], -clip), clip)
            a = _actor_mean(weights, biases, activation, squash, x, hidden)
            s = min(max(a, -1.0), 1.0)
            along = 0.0
            for i in range(3):
                action = float(np.float32(s * obs[rules.OBS_NULL + i]))
                along += action * obs[rules.OBS_NULL + i]
                nu[i] = nu_max * min(max(action, -1.0), 1.0)
            speeds[b, st.step] = along * nu_max
            twin_step(m, loop, task, st, nu, T0, T1, out, empty, none, 0)


