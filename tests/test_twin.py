"""envs.twin: the batched torch twin of the closed loop against MuJoCo, and its gradients.

MuJoCo (``SpaceManipulator-v0``) is the truth. The twin assumes ideal tracking, so its torque
differs from the env's by the computed-torque loop's lag: 3.0e-4 relative at worst on the 42
episodes below (mean 9e-5), hand errors by a few µm. Everything runs eagerly on short or
batched episodes, so no test compiles.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

from envs.dynamics import SINGULAR_SIGMA
from envs.space_manipulator import SpaceManipulatorEnv
from envs.tasks import VALIDATION_SEEDS
from envs.twin import Twin, TwinSettings, chain_terms, damped_pinv, null_vector
from policies.optimal import NullProfilePolicy, ProfileSolver, SolverConfig, agent_step_basis, replay
from tests.conftest import set_state

torch.set_num_threads(1)

#: 20 validation tasks spread over the range, plus the reference task (None).
SEEDS = [None] + list(VALIDATION_SEEDS[::50][:20])
TORQUE_RTOL = 1e-3  # issue 10's goal for the twin's episode torque (3.0e-4 seen, 9e-5 mean)
HAND_ATOL = 1e-5  # m: final and largest hand errors (3.2e-6 seen; success needs < 1 cm and ≤ 5 cm)


def _envs(**kwargs) -> dict[str, SpaceManipulatorEnv]:
    return {task: gym.make("envs:SpaceManipulator-v0", task=task, **kwargs).unwrapped
            for task in ("reference", "random")}


def _reset(envs_: dict[str, SpaceManipulatorEnv], seed: int | None) -> SpaceManipulatorEnv:
    env = envs_["reference" if seed is None else "random"]
    env.reset(seed=seed)
    return env


# ----------------------------------------------------------------------------- chain terms
def test_chain_terms_equal_mujocos_free_floating_dynamics():
    """J*, H*, c*, F, the hand, the damped J*⁺ and n at random MuJoCo states (zero momentum),
    from the closed forms of envs.twin against envs.dynamics (mj_fullM, mj_jacSite, qfrc_bias)."""
    env = SpaceManipulatorEnv()
    env.reset(seed=0)
    const = Twin.from_env(env).const
    rng = np.random.default_rng(3)
    n_states = 16
    q = rng.uniform(-np.pi, np.pi, (n_states, 3))
    q[:3] = [[0.0, 0.02, -0.01], [np.pi, 1e-3, 0.0], [0.01, 0.0, 0.0]]  # stretched, in line with the base: damped J*⁺
    qdot = rng.uniform(-1.5, 1.5, (n_states, 3))
    base = np.column_stack([rng.uniform(-0.5, 0.5, (n_states, 2)), rng.uniform(-np.pi, np.pi, n_states)])
    expected = {k: [] for k in ("J", "H", "c", "F", "hand", "pinv", "n")}
    base_body = env.dynamics.body_ids[0]
    for i in range(n_states):
        set_state(env, q[i], qdot[i], base[i])
        terms = env.terms()
        for key, value in (("J", terms.J_star), ("H", terms.H_star), ("c", terms.c_star), ("F", terms.F),
                           ("hand", env.hand_position() - env.data.subtree_com[base_body, :2]),
                           ("pinv", terms.pinv()[0]), ("n", env.null_vector())):
            expected[key].append(np.array(value))
    env.close()
    got = chain_terms(const, torch.as_tensor(q), torch.as_tensor(base[:, 2]), torch.as_tensor(qdot))
    pinv = damped_pinv(got.J)
    sigma_min = torch.linalg.svdvals(got.J)[:, -1]
    assert (sigma_min[:3] < SINGULAR_SIGMA).all() and (sigma_min[3:] >= SINGULAR_SIGMA).any()
    for key, value in (("J", got.J), ("H", got.H), ("c", got.c), ("F", got.F), ("hand", got.hand), ("pinv", pinv),
                       ("n", null_vector(got.J))):
        want = np.array(expected[key])
        scale = max(1.0, np.abs(want).max())
        np.testing.assert_allclose(value.numpy(), want, rtol=0, atol=1e-12 * scale, err_msg=key)
    # the damping is on where it should be: J*⁺J* = I on the 2-D task space only away from it
    JP = got.J @ pinv
    eye = torch.eye(2, dtype=torch.float64)
    assert (torch.linalg.matrix_norm(JP[3:] - eye) < 1e-12).all()
    assert (torch.linalg.matrix_norm(JP[:3] - eye) > 1e-3).all()


# ----------------------------------------------------------------------------- vs MuJoCo
def test_episode_torque_success_and_errors_follow_mujoco():
    """Issue 10's figure: worst relative error of ``episode_torque`` over 21 tasks (the
    reference and 20 validation tasks), for the zero action and a random 12-coefficient
    null-speed B-spline each (uniform in ±0.3 rad/s), one batched twin rollout of all 42;
    the MuJoCo side replays the same profiles with ``NullProfilePolicy``."""
    envs_ = _envs()
    twin = Twin.from_env(envs_["random"])
    basis = agent_step_basis(12, envs_["random"])
    rng = np.random.default_rng(0)
    coefficients = np.vstack([np.zeros((len(SEEDS), 12)), rng.uniform(-0.3, 0.3, (len(SEEDS), 12))])
    seeds = SEEDS + SEEDS
    with torch.no_grad():
        speeds = torch.as_tensor(coefficients @ basis.T)
        out = twin.rollout(twin.tasks_from_seeds(seeds), twin.null_speed_policy(speeds))
    infos = [replay(_reset(envs_, s), c) for s, c in zip(seeds, coefficients)]
    torque = np.array([i["episode_torque"] for i in infos])
    rel = np.abs(out.torque.numpy() / torque - 1)
    assert rel.max() <= TORQUE_RTOL, (rel.max(), seeds[int(rel.argmax())])
    assert rel.mean() <= 3e-4, rel.mean()
    np.testing.assert_array_equal(out.success.numpy(), [i["success"] for i in infos])
    np.testing.assert_array_equal(out.diverged.numpy(), [i["diverged"] for i in infos])
    np.testing.assert_allclose(out.max_error.numpy(), [i["max_hand_error"] for i in infos], rtol=0, atol=HAND_ATOL)
    np.testing.assert_allclose(out.final_error.numpy(), [i["final_hand_error"] for i in infos], rtol=0,
                               atol=HAND_ATOL)
    np.testing.assert_allclose(out.state.q0.numpy(), [i["base_attitude_change"] for i in infos], rtol=0, atol=1e-6)
    # the random profiles move the arm differently: other torques, other base rotations
    assert np.median(np.abs(torque[len(SEEDS):] / torque[:len(SEEDS)] - 1)) > 0.1
    assert np.abs(out.state.q0.numpy()[len(SEEDS):] - out.state.q0.numpy()[:len(SEEDS)]).max() > 0.05


def test_twin_started_mid_episode_finishes_the_mujoco_episode():
    """``Twin.state_from_env`` after 30 (reference task) and 60 (a validation task) of 100
    steps of random profiles, both continued in one batch: the rest of each episode's torque
    as MuJoCo measures it, and the same end."""
    envs_ = _envs()
    twin = Twin.from_env(envs_["random"])
    basis = agent_step_basis(12, envs_["random"])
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
        assert int(state.step) == split and float(state.torque) == env.episode_torque
        np.testing.assert_allclose(twin.hand(state, task).numpy()[0], env.hand_position(), atol=1e-6)
        states.append(state)
        tasks.append(task)
        so_far.append(env.episode_torque)
        while True:
            obs, _, terminated, truncated, info = env.step(policy.predict(obs)[0])
            if terminated or truncated:
                break
        rest_mujoco.append(info["episode_torque"] - so_far[-1])
        infos.append(info)
    with torch.no_grad():
        out = twin.rollout(type(tasks[0]).cat(tasks), twin.null_speed_policy(torch.as_tensor(np.array(speeds))),
                           state=type(states[0]).cat(states))
    rest_twin = out.torque.numpy() - so_far
    np.testing.assert_allclose(rest_twin, rest_mujoco, rtol=TORQUE_RTOL)
    assert out.success.tolist() == [i["success"] for i in infos] == [True, True]
    np.testing.assert_allclose(out.final_error.numpy(), [i["final_hand_error"] for i in infos], atol=HAND_ATOL)


# ----------------------------------------------------------------------------- gradients
def test_gradients_equal_central_differences_of_the_twin():
    """∂f/∂c of the solver's objective (smooth torque + error penalties) by autograd through
    1 s episodes, against central differences (h = 1e-5 rad/s) of the same twin, for all 8
    coefficients on two tasks. Seen: 1.7e-9 of the gradient's norm at worst (1e-6 of the
    smallest component); the differences' truncation (~h²) and rounding (~1e-16/h) errors
    are of that size, so the bound is 1e-7."""
    settings = TwinSettings(duration=1.0)
    solver = ProfileSolver(settings, SolverConfig(n_coef=8))
    twin = solver.fine
    tasks = twin.tasks_from_seeds([VALIDATION_SEEDS[5], VALIDATION_SEEDS[6]])
    x = torch.as_tensor(np.random.default_rng(2).uniform(-0.4, 0.4, (2, 8)))
    f, g, out = solver.objective(twin, tasks, x)
    assert out.success.all() and torch.isfinite(g).all()
    h = 1e-5
    # one batch: rows (task b, coefficient i, ±h)
    rows, probes = [], []
    for b in range(2):
        for i in range(8):
            for sign in (1.0, -1.0):
                probe = x[b].clone()
                probe[i] += sign * h
                rows.append(b)
                probes.append(probe)
    fd_f, _, _ = solver.objective(twin, tasks.index(torch.tensor(rows)), torch.stack(probes), grad=False)
    fd = ((fd_f[0::2] - fd_f[1::2]) / (2 * h)).reshape(2, 8)
    scale = torch.linalg.vector_norm(g, dim=1, keepdim=True)
    assert (scale > 10.0).all()  # a real slope [N·m·s per rad/s]
    assert ((g - fd).abs() / scale).max() <= 1e-7, (g, fd)


# ----------------------------------------------------------------------------- batching, failure
def test_rows_are_independent_and_divergence_is_flagged_without_nan():
    """A task's rollout and gradient are the same alone or in any batch, also beside a row that
    diverges; that row (a target 10 m away) ends flagged, finite, unsuccessful, with a
    finite gradient, and rows may start at different steps."""
    settings = TwinSettings(duration=1.0)
    solver = ProfileSolver(settings, SolverConfig(n_coef=6))
    twin = solver.fine
    good = twin.tasks_from_seeds([VALIDATION_SEEDS[9], VALIDATION_SEEDS[10]])
    far = twin.tasks(good.q_start[:1], good.start[:1] + torch.tensor([[10.0, 0.0]], dtype=torch.float64))
    rng = np.random.default_rng(4)
    x = torch.as_tensor(rng.uniform(-0.5, 0.5, (3, 6)))

    f_alone, g_alone, out_alone = solver.objective(twin, good.index(slice(1, 2)), x[1:2])
    batch = type(good).cat([good.index(slice(0, 1)), far, good.index(slice(1, 2))])
    f, g, out = solver.objective(twin, batch, x[[0, 2, 1]])
    torch.testing.assert_close(f[2:], f_alone, rtol=1e-13, atol=0)
    torch.testing.assert_close(g[2:], g_alone, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(out.torque[2:], out_alone.torque, rtol=1e-13, atol=0)
    assert out.diverged.tolist() == [False, True, False] and out.success.tolist() == [True, False, True]
    assert torch.isinf(f[1]) and torch.isfinite(g).all()
    for value in (out.torque, out.smooth_torque, out.max_error, out.final_error, out.state.q, out.state.qdot):
        assert torch.isfinite(value).all()
    assert out.max_error[1] > settings.divergence_error and out.max_error[[0, 2]].max() < settings.success_max_error

    # rows at different steps: row 1 continues from row 0's state after 4 steps
    speeds = torch.as_tensor(agent_step_basis(6, settings)) @ x[0]
    with torch.no_grad():
        full = twin.rollout(good.index([0]), twin.null_speed_policy(speeds[None]))
        state = twin.reset(good.index([0, 0]))
        policy = twin.null_speed_policy(speeds[None].repeat(2, 1))
        for _ in range(4):
            state, _ = twin.step(state, good.index([0, 0]), policy(state, good.index([0, 0])))
        mixed = type(state).cat([twin.reset(good.index([0])), state.index([1])])
        both = twin.rollout(good.index([0, 0]), policy, state=mixed)
    torch.testing.assert_close(both.torque, full.torque.repeat(2), rtol=1e-13, atol=0)
