"""The solver's and ``mpc``'s objective of a profile, and its exact gradient (numba).

A profile's null speed s_k [rad/s] per agent step becomes the env action s·n(q)/ν_max, clipped
(:func:`null_speed_action`); in the ``path`` modes its other channels are the path action (clipped). The twin
(``envs.kernel.twin``) runs the episode, and its tangents give the gradient with respect to the profile's
coefficients in forward mode.
"""

from __future__ import annotations

from envs import compiled

compiled.configure()

import math  # noqa: E402

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

from envs.kernel.chain import T_J, T_SIZE, along, null_vector, null_vector_tangent  # noqa: E402
from envs.kernel.layout import D_ERR, D_EXCESS, D_MAX, D_Q, D_SIZE, D_SMOOTH, L_NU_MAX, S_SIZE  # noqa: E402
from envs.kernel.twin import is_done, state_terms, twin_step  # noqa: E402


@njit(cache=True)
def null_speed_action(loop, T, speed: float, nu):
    """ν [3, rad/s] of a null speed s [rad/s] along n(q): the env action s·n/ν_max, clipped to
    [−1, 1], times ν_max (``NullProfilePolicy``'s replay); returns (n1, n2, n3, norm, clipped [3])."""
    nu_max = loop[L_NU_MAX]
    n1, n2, n3, norm = null_vector(T)
    a = (speed * n1 / nu_max, speed * n2 / nu_max, speed * n3 / nu_max)
    c1, c2, c3 = min(max(a[0], -1.0), 1.0), min(max(a[1], -1.0), 1.0), min(max(a[2], -1.0), 1.0)
    nu[0], nu[1], nu[2] = nu_max * c1, nu_max * c2, nu_max * c3
    return n1, n2, n3, norm, (c1 == a[0], c2 == a[1], c3 == a[2])


@njit(cache=True)
def profile_action(loop, T, profile, k: int, nu):
    """ν [rad/s] and, in the ``path`` modes, the path action of agent step k of a profile [n_steps × C] into ``nu``
    [3 + C − 1]: channel 0 the null speed (:func:`null_speed_action`), channels 1 … C − 1 the path action
    (along, across), clipped to [−1, 1]. Returns :func:`null_speed_action`'s (n1, n2, n3, norm, not clipped [3])."""
    n1, n2, n3, norm, free = null_speed_action(loop, T, profile[k, 0], nu)
    for c in range(1, profile.shape[1]):
        nu[2 + c] = min(max(profile[k, c], -1.0), 1.0)
    return n1, n2, n3, norm, free


@njit(cache=True)
def rollout_profile(m, loop, task, st, speeds, T0, T1, out) -> None:
    """Run the row's episode to its end, replaying profiles ``speeds`` [n_steps × C] (one row per agent step;
    those before ``st.step`` unused; :func:`profile_action`'s channels), in place. ``T0``, ``T1`` [T_SIZE],
    ``out`` [S_SIZE]."""
    nu = np.zeros(5)
    empty = np.empty((D_SIZE, 0))
    none = np.empty((5, 0))
    state_terms(m, st, T0, False)  # twin_step leaves T0 at each new state
    while not is_done(loop, st):
        profile_action(loop, T0, speeds, st.step, nu)
        twin_step(m, loop, task, st, nu, T0, T1, out, empty, none, 0)


@njit(cache=True)
def profile_objective(m, loop, task, st, offset, basis, coefficients, weights, grad, T0, T1, out) -> float:
    """The solver's and ``mpc``'s objective of a profile, and its exact gradient.

    The profile has C channels (:func:`profile_action`): the null speed [rad/s] and, in the ``path`` modes, the
    path action along and across the line. At agent step k channel c is
    offset[k, c] + Σ_p basis[k, p] · coefficients[p·C + c] (any affine family: a B-spline over the episode, or
    corrections to a plan over the steps left); the row's episode runs from ``st`` (in place) to its end. The
    objective is the smooth torque ∫Σ(√(τ² + ε²) − ε)dt of the steps run, plus
    weights[0]·((100·relu(e_final − weights[1]))² + (100·relu(e_max − weights[2]))²) on hand
    errors [m] past the allowances, plus weights[3]·∫Σ relu(|τᵢ| − limᵢ)² dt [N²·m²·s] of the torque asked beyond
    the joints' limits where ``weights`` has a fourth entry (the twin keeps ideal tracking where the plant saturates,
    so a plan that stays below the limit is one the twin models); +∞ if the row diverges.

    Args:
        offset: [n_steps × C]; basis: [n_steps × P]; coefficients: [P·C]; weights: [3] or [4].
        grad: [P·C] ∂f/∂coefficients (forward mode, one lane per coefficient), written when it has P·C
            entries (an empty one: no gradient). A coefficient's lane starts at its basis column's
            first nonzero step (columns in that order, as a B-spline's): before it, its tangent is zero.
        T0, T1: [T_SIZE] scratch; out: [S_SIZE] scratch.
    """
    C = offset.shape[1]
    P = basis.shape[1]
    lanes = P * C if grad.shape[0] > 0 else 0
    tan = np.zeros((D_SIZE, lanes))
    dnu = np.zeros((5, lanes))
    nu = np.zeros(5)
    first = np.empty(lanes, dtype=np.int64)  # each lane's first step with a nonzero basis entry
    ordered = True
    for l in range(lanes):
        p = l // C
        first[l] = basis.shape[0]
        for k in range(basis.shape[0]):
            if basis[k, p] != 0.0:
                first[l] = k
                break
        if l > 0 and first[l] < first[l - 1]:
            ordered = False
    profile = np.empty((1, C))
    smooth0, excess0 = st.smooth, st.excess
    state_terms(m, st, T0, lanes > 0)  # twin_step leaves T0 at each new state
    while not is_done(loop, st):
        k = st.step
        for c in range(C):
            value = offset[k, c]
            for p in range(P):
                value += basis[k, p] * coefficients[p * C + c]
            profile[0, c] = value
        speed = profile[0, 0]
        n1, n2, n3, norm, free = profile_action(loop, T0, profile, 0, nu)
        active = lanes
        if ordered:
            active = 0
            while active < lanes and first[active] <= k:
                active += 1
        for l in range(active):  # dν = [not clipped]·(ds n + s dn); a path action's lane: [not clipped]·basis
            p, c = l // C, l % C
            dq1, dq2, dq3 = tan[D_Q, l], tan[D_Q + 1, l], tan[D_Q + 2, l]
            dJ = (along(T0, T_J, dq1, dq2, dq3), along(T0, T_J + 1, dq1, dq2, dq3),
                  along(T0, T_J + 2, dq1, dq2, dq3), along(T0, T_J + 3, dq1, dq2, dq3),
                  along(T0, T_J + 4, dq1, dq2, dq3), along(T0, T_J + 5, dq1, dq2, dq3))
            g1, g2, g3 = null_vector_tangent(T0, n1, n2, n3, norm, dJ)
            dspeed = basis[k, p] if c == 0 else 0.0
            dnu[0, l] = (dspeed * n1 + speed * g1) if free[0] else 0.0
            dnu[1, l] = (dspeed * n2 + speed * g2) if free[1] else 0.0
            dnu[2, l] = (dspeed * n3 + speed * g3) if free[2] else 0.0
            for j in range(1, C):
                dnu[2 + j, l] = basis[k, p] if (c == j and abs(profile[0, j]) < 1.0) else 0.0
        twin_step(m, loop, task, st, nu, T0, T1, out, tan, dnu, active)
    if not st.alive:
        for l in range(lanes):
            grad[l] = 0.0
        return math.inf
    w, final_allow, max_allow = weights[0], weights[1], weights[2]
    final_excess = 100.0 * max(st.error - final_allow, 0.0)
    max_excess = 100.0 * max(st.max_error - max_allow, 0.0)
    for l in range(lanes):
        grad[l] = tan[D_SMOOTH, l] + w * 200.0 * (final_excess * tan[D_ERR, l] + max_excess * tan[D_MAX, l])
    f = st.smooth - smooth0 + w * (final_excess * final_excess + max_excess * max_excess)
    if weights.shape[0] > 3 and weights[3] > 0.0:  # the torque asked beyond the joints' limits
        for l in range(lanes):
            grad[l] += weights[3] * tan[D_EXCESS, l]
        f += weights[3] * (st.excess - excess0)
    return f


@njit(cache=True)
def profile_objectives(m, loop, tasks, states, offsets, basis, coefficients, weights, f, grad) -> None:
    """:func:`profile_objective` of B rows: tasks, states [B] (advanced in place), offsets [B × n_steps × C],
    coefficients [B × P·C], f [B], grad [B × P·C] (or [B × 0]: no gradient). ``basis`` [n_steps × P] is shared."""
    T0, T1, out = np.empty(T_SIZE), np.empty(T_SIZE), np.empty(S_SIZE)
    for b in range(tasks.shape[0]):
        f[b] = profile_objective(m, loop, tasks[b], states[b], offsets[b], basis, coefficients[b], weights, grad[b],
                                 T0, T1, out)


@njit(cache=True)
def rollout_profiles(m, loop, tasks, states, speeds) -> None:
    """:func:`rollout_profile` of B rows: tasks, states [B] (in place), speeds [B × n_steps × C]."""
    T0, T1, out = np.empty(T_SIZE), np.empty(T_SIZE), np.empty(S_SIZE)
    for b in range(tasks.shape[0]):
        rollout_profile(m, loop, tasks[b], states[b], speeds[b], T0, T1, out)

