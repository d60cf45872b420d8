"""envs.twin: the kernel's closed loop without MuJoCo, against MuJoCo, and its exact gradients.

MuJoCo (``SpaceManipulator-v0``) is the truth. The twin assumes ideal tracking, so its torque
differs from the env's by the computed-torque loop's lag: 3.0e-4 relative at worst on the 42
episodes below (mean 9e-5), hand errors by a few µm.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from envs import kernel
from envs.rules import SINGULAR_SIGMA
from envs.settings import EnvSettings
from envs.space_manipulator import SpaceManipulatorEnv
from envs.seeds import VALIDATION_SEEDS
from envs.twin import Twin
from policies.optimal import (
    NullProfilePolicy,
    ProfileSolver,
    SolverConfig,
    agent_step_basis,
    replay,
)

#: 20 validation tasks spread over the range, plus the reference task (None).
SEEDS = [None] + list(VALIDATION_SEEDS[::50][:20])
TORQUE_RTOL = 1e-3  # the goal for the twin's episode torque against MuJoCo (3.0e-4 seen, 9e-5 mean)
HAND_ATOL = 1e-5  # m: final and largest hand errors (3.2e-6 seen; success needs < 1 cm and ≤ 5 cm)


def _null_vectors(twin: Twin, states: np.ndarray) -> np.ndarray:
    """Unit null vectors n [B×3] of J* at twin states, as ``Twin.rollout`` turns null speeds into actions."""
    out, T = np.zeros((len(states), 3)), np.zeros(kernel.T_VALUES)
    for i, state in enumerate(states):
        kernel.state_terms(twin.chain, state, T, False)
        out[i] = kernel.null_vector(T)[:3]
    return out


def _envs(**kwargs) -> dict[str, SpaceManipulatorEnv]:
    return {task: gym.make("envs:SpaceManipulator-v0", task=task, **kwargs).unwrapped
            for task in ("reference", "random")}


def _reset(envs_: dict[str, SpaceManipulatorEnv], seed: int | None) -> SpaceManipulatorEnv:
    env = envs_["reference" if seed is None else "random"]
    env.reset(seed=seed)
    return env


# ----------------------------------------------------------------------------- vs MuJoCo
def test_episode_torque_success_and_errors_follow_mujoco():
    """The twin-vs-MuJoCo figure (goal ≤ 1e-3): worst relative error of ``episode_torque`` over 21 tasks (the
    reference and 20 validation tasks), for the zero action and a random 12-coefficient
    null-speed B-spline each (uniform in ±0.3 rad/s), one batched twin rollout of all 42;
    the MuJoCo side replays the same profiles with ``NullProfilePolicy``."""
    envs_ = _envs()
    twin = Twin.from_env(envs_["random"])
    basis = agent_step_basis(12, twin.settings)
    rng = np.random.default_rng(0)
    coefficients = np.vstack([np.zeros((len(SEEDS), 12)), rng.uniform(-0.3, 0.3, (len(SEEDS), 12))])
    seeds = SEEDS + SEEDS
    out = twin.rollout(twin.tasks_from_seeds(seeds), coefficients @ basis.T)
    infos = [replay(_reset(envs_, s), c) for s, c in zip(seeds, coefficients)]
    torque = np.array([i["episode_torque"] for i in infos])
    rel = np.abs(out.torque / torque - 1)
    assert rel.max() <= TORQUE_RTOL, (rel.max(), seeds[int(rel.argmax())])
    assert rel.mean() <= 3e-4, rel.mean()
    np.testing.assert_array_equal(out.success, [i["success"] for i in infos])
    np.testing.assert_array_equal(out.diverged, [i["diverged"] for i in infos])
    np.testing.assert_allclose(out.max_error, [i["max_hand_error"] for i in infos], rtol=0, atol=HAND_ATOL)
    np.testing.assert_allclose(out.final_error, [i["final_hand_error"] for i in infos], rtol=0, atol=HAND_ATOL)
    np.testing.assert_allclose(out.states["q0"], [i["base_attitude_change"] for i in infos], rtol=0, atol=1e-6)
    # the random profiles move the arm differently: other torques, other base rotations
    assert np.median(np.abs(torque[len(SEEDS):] / torque[:len(SEEDS)] - 1)) > 0.1
    assert np.abs(out.states["q0"][len(SEEDS):] - out.states["q0"][:len(SEEDS)]).max() > 0.05


def test_twin_started_mid_episode_finishes_the_mujoco_episode():
    """``Twin.state_from_env`` after 30 (reference task) and 60 (a validation task) of 100
    steps of random profiles, both continued in one batch: the rest of each episode's torque
    as MuJoCo measures it, and the same end."""
    envs_ = _envs()
    twin = Twin.from_env(envs_["random"])
    basis = agent_step_basis(12, twin.settings)
    rng = np.random.default_rng(7)
    states, tasks, speeds, so_far, rest_mujoco, infos = [], [], [], [], [], []
    for seed, split in ((None, 30), (VALIDATION_SEEDS[123], 60)):
        env = envs_["reference" if seed is None else "random"]
        obs, _ = env.reset(seed=seed)
        speeds.append(basis @ rng.uniform(-0.3, 0.3, 12))
        policy = NullProfilePolicy(speeds[-1])
        policy.reset(env)
        for _ in range(split):
            obs, *_ = env.step(policy.predict(obs)[0])
        state, task = twin.state_from_env(env)
        assert int(state["step"][0]) == split and float(state["torque"][0]) == env.episode_torque
        twin_obs, _ = twin.observe(state, task, env.prev_action[None])
        np.testing.assert_allclose(twin_obs[0, 16:18], obs[16:18], atol=1e-5)  # the hand, through the remaining line
        states.append(state)
        tasks.append(task)
        so_far.append(env.episode_torque)
        while True:
            obs, _, terminated, truncated, info = env.step(policy.predict(obs)[0])
            if terminated or truncated:
                break
        rest_mujoco.append(info["episode_torque"] - so_far[-1])
        infos.append(info)
    out = twin.rollout(np.concatenate(tasks), np.array(speeds), states=np.concatenate(states))
    rest_twin = out.torque - so_far
    np.testing.assert_allclose(rest_twin, rest_mujoco, rtol=TORQUE_RTOL)
    assert out.success.tolist() == [i["success"] for i in infos] == [True, True]
    np.testing.assert_allclose(out.final_error, [i["final_hand_error"] for i in infos], atol=HAND_ATOL)


def test_stretched_arm_gets_the_damped_inverse_in_the_twin_too():
    """Near the stretched singularity (σ_min(J*) < SINGULAR_SIGMA) the twin's J*⁺ is the env's damped one:
    the same observations (null vector included) at the same stretched states."""
    env = SpaceManipulatorEnv(reach_margin=0.0)
    twin = Twin.from_env(env)
    for q in ([0.0, 0.02, -0.01], [0.01, 0.0, 0.0]):
        obs, _ = env.reset(options={"q0": q, "displacement": [-0.3, 0.2]})
        assert np.linalg.svd(env.terms().J_star, compute_uv=False)[-1] < SINGULAR_SIGMA
        state, task = twin.state_from_env(env)
        twin_obs, _ = twin.observe(state, task, np.zeros((1, 3)))
        np.testing.assert_allclose(twin_obs[0], obs, atol=2e-6)


# ----------------------------------------------------------------------------- gradients
@pytest.mark.parametrize("control_dt", [0.005, 0.05], ids=["exact-5ms", "coarse-50ms"])
def test_gradients_equal_central_differences_of_the_twin(control_dt):
    """∂f/∂c of the solver's objective (smooth torque + error penalties) by the kernel's forward-mode
    tangents through 2 s episodes, against central differences (h = 1e-5 rad/s) of the same twin, for
    all 8 coefficients on two tasks, at the exact and the coarse tick. The differences' truncation
    (~h²) and rounding (~1e-16/h) errors bound the agreement near 1e-8 of the gradient's norm."""
    solver = ProfileSolver(Twin(EnvSettings(duration=2.0).with_tick(control_dt)), SolverConfig(n_coef=8))
    twin = solver.fine
    tasks = twin.tasks_from_seeds([VALIDATION_SEEDS[5], VALIDATION_SEEDS[6]])
    x = np.random.default_rng(2).uniform(-0.4, 0.4, (2, 8))
    f, g = solver.objective(twin, tasks, x)
    assert np.isfinite(f).all() and np.isfinite(g).all()
    h = 1e-5
    rows = np.repeat(np.arange(2), 16)
    probes = np.repeat(x, 16, axis=0)
    for r in range(32):
        probes[r, (r % 16) // 2] += h if r % 2 == 0 else -h
    fd_f, _ = solver.objective(twin, tasks[rows], probes, grad=False)
    fd = ((fd_f[0::2] - fd_f[1::2]) / (2 * h)).reshape(2, 8)
    scale = np.linalg.norm(g, axis=1, keepdims=True)
    assert (scale > 10.0).all()  # a real slope [N·m·s per rad/s]
    assert (np.abs(g - fd) / scale).max() <= 1e-7, (g, fd)


def test_gradient_through_the_error_penalties():
    """A profile that overshoots the 80 % allowances: the penalty terms carry gradient, and it is exact."""
    solver = ProfileSolver(Twin(EnvSettings(duration=1.0).with_tick(0.05)), SolverConfig(n_coef=5))
    twin = solver.fine
    tasks = twin.tasks_from_seeds([VALIDATION_SEEDS[3]])
    weights = solver.weights.copy()
    weights[1:] = 1e-6  # a tiny allowance: the real errors exceed it
    x = np.array([[0.9, -0.9, 0.9, -0.9, 0.9]])
    f, g, _ = twin.objective(tasks, solver.basis, x, weights)
    f0, _, _ = twin.objective(tasks, solver.basis, x, np.r_[0.0, weights[1:]], gradient=False)
    assert f[0] > f0[0] + 1.0  # the penalty is on
    h = 1e-4  # f is ~5e4 here: rounding (1e-16·f/h) would swamp a smaller step
    for i in range(5):
        e = np.eye(5)[i] * h
        fp, _, _ = twin.objective(tasks, solver.basis, x + e, weights, gradient=False)
        fm, _, _ = twin.objective(tasks, solver.basis, x - e, weights, gradient=False)
        assert g[0, i] == pytest.approx((fp[0] - fm[0]) / (2 * h), abs=1e-7 * np.abs(g).max())


# ----------------------------------------------------------------------------- batching, failure
def test_rows_are_independent_and_divergence_is_flagged_without_nan():
    """A task's rollout and gradient are the same alone or in any batch, also beside a row that
    diverges; that row (a target 10 m away) ends flagged, finite, unsuccessful, with a
    zero gradient, and rows may start at different steps."""
    settings = EnvSettings(duration=1.0)
    solver = ProfileSolver(Twin(settings), SolverConfig(n_coef=6))
    twin = solver.fine
    good = twin.tasks_from_seeds([VALIDATION_SEEDS[9], VALIDATION_SEEDS[10]])
    far = twin.tasks(good["q_start"][:1], good["start"][:1] + np.array([[10.0, 0.0]]))
    rng = np.random.default_rng(4)
    x = rng.uniform(-0.5, 0.5, (3, 6))

    f_alone, g_alone = solver.objective(twin, good[1:2], x[1:2])
    batch = np.concatenate([good[0:1], far, good[1:2]])
    f, g = solver.objective(twin, batch, x[[0, 2, 1]])
    np.testing.assert_array_equal(f[2:], f_alone)
    np.testing.assert_array_equal(g[2:], g_alone)
    out = solver.replay(twin, batch, x[[0, 2, 1]])
    assert out.diverged.tolist() == [False, True, False] and out.success.tolist() == [True, False, True]
    assert np.isinf(f[1]) and np.isfinite(g).all() and not g[1].any()
    for value in (out.torque, out.smooth_torque, out.max_error, out.final_error, out.states["q"], out.states["qd"]):
        assert np.isfinite(value).all()
    assert out.max_error[1] > settings.divergence_error and out.max_error[[0, 2]].max() < settings.success_max_error

    # rows at different steps: row 1 continues from row 0's state after 4 steps
    speeds = (agent_step_basis(6, settings) @ x[0])[None].repeat(2, 0)
    full = twin.rollout(good[[0]], speeds[:1])
    state = twin.reset(good[[0]])
    for _ in range(4):
        twin.step(state, good[[0]], speeds[:1, [int(state["step"][0])]] * _null_vectors(twin, state))
    mixed = np.concatenate([twin.reset(good[[0]]), state])
    both = twin.rollout(good[[0, 0]], speeds, states=mixed)
    np.testing.assert_allclose(both.torque, full.torque.repeat(2), rtol=1e-13)
