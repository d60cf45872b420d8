"""Free-floating dynamics pinned to the simulation: the kernel's J*, H*, c*, F against MuJoCo, and momentum."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from conftest import random_bent_q, set_state, terms_match_reduction_at_a_random_state
from reference_dynamics import PlanarReference

from envs.settings import DEFAULT_XML
from envs.space_manipulator import SpaceManipulatorEnv


def test_kernel_terms_equal_the_reference_reduction_of_the_full_model(env):
    """J*, H*, c*, F in closed form (the kernel, constants from the MJCF) against the NumPy reference's
    6-dof Lagrangian model reduced under zero momentum, at random states and base poses."""
    rng = np.random.default_rng(0)
    reference = PlanarReference(env.model)
    for _ in range(20):
        ours, theirs = terms_match_reduction_at_a_random_state(env, reference, rng)
        np.testing.assert_allclose(env.terms().pinv()[0], np.linalg.pinv(theirs.J_star), rtol=1e-10, atol=1e-12)


def test_generalized_jacobian_and_attitude_row_match_simulated_motion(env):
    rng = np.random.default_rng(2)
    h = env.model.opt.timestep = 1e-3  # a short step for the central difference (this env only)
    # Central difference over two MuJoCo steps, compared with J*·q̇ and F·q̇ at the middle state.
    for _ in range(5):
        qdot = rng.uniform(-0.5, 0.5, 3)
        set_state(env, random_bent_q(rng), qdot, base_pose=np.r_[rng.uniform(-1, 1, 2), rng.uniform(-np.pi, np.pi)])
        positions, states = [], []
        for _ in range(3):
            mujoco.mj_forward(env.model, env.data)
            positions.append(np.r_[env.data.site_xpos[env.hand_site, :2], env.data.qpos[2]])
            states.append((env.data.qpos.copy(), env.data.qvel.copy()))
            mujoco.mj_step(env.model, env.data)
        fd = (positions[2] - positions[0]) / (2 * h)
        env.data.qpos[:], env.data.qvel[:] = states[1]
        mujoco.mj_forward(env.model, env.data)
        env.invalidate_caches()
        terms = env.terms()
        qdot_mid = env.data.qvel[3:]
        np.testing.assert_allclose(terms.J_star @ qdot_mid, fd[:2], rtol=1e-5, atol=1e-8)
        np.testing.assert_allclose(terms.F @ qdot_mid, fd[2], rtol=1e-5, atol=1e-9)


def test_kernel_hand_is_mujocos_site(env):
    """The controller reads the hand by the kernel's kinematics from qpos: MuJoCo's site, to rounding."""
    from envs import kernel

    rng = np.random.default_rng(6)
    for _ in range(10):
        set_state(env, random_bent_q(rng), base_pose=np.r_[rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi)])
        q = env.data.qpos
        hand = kernel.hand_from_base(env.controller_model, *q.tolist())
        np.testing.assert_allclose(hand, env.data.site_xpos[env.hand_site, :2], atol=1e-12)
        com = kernel.com_from_base(env.controller_model, *q.tolist())
        np.testing.assert_allclose(com, env.data.subtree_com[env.base_body, :2], atol=1e-12)


def test_generalized_inertia_matches_kinetic_energy(env):
    env.model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    rng = np.random.default_rng(3)
    for _ in range(5):
        qdot = rng.uniform(-0.5, 0.5, 3)
        set_state(env, random_bent_q(rng), qdot)
        mujoco.mj_energyVel(env.model, env.data)
        kinetic = env.data.energy[1]
        assert 0.5 * qdot @ env.terms().H_star @ qdot == pytest.approx(kinetic, rel=1e-10)
        # H* is symmetric positive definite
        np.testing.assert_allclose(env.terms().H_star, env.terms().H_star.T, atol=1e-9)
        assert np.all(np.linalg.eigvalsh(env.terms().H_star) > 0)


def test_computed_torque_gives_commanded_joint_acceleration(env):
    """τ = H* u + c* makes MuJoCo's q̈ equal u, with zero force on the base."""
    rng = np.random.default_rng(4)
    for _ in range(5):
        set_state(env, random_bent_q(rng), rng.uniform(-0.8, 0.8, 3))
        terms = env.terms()
        u = rng.uniform(-1, 1, 3)
        env.data.ctrl[:] = terms.H_star @ u + terms.c_star
        mujoco.mj_forward(env.model, env.data)
        np.testing.assert_allclose(env.data.qacc[3:], u, rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(env.data.qfrc_actuator[:3], 0.0)


def test_kernel_jacobians_equal_central_differences():
    """∂(J*, H*, F, hand, c*)/∂q and ∂c*/∂q̇ of ``envs.kernel.terms`` against central differences."""
    from envs import kernel
    from envs.dynamics import chain_constants

    m = chain_constants(mujoco.MjModel.from_xml_path(DEFAULT_XML))
    rng = np.random.default_rng(7)
    h = 1e-6
    for _ in range(10):
        q, w = random_bent_q(rng), rng.uniform(-1, 1, 3)
        T = np.zeros(kernel.T_SIZE)
        kernel.terms(m, *q, *w, T, True)
        for j in range(3):
            e = np.eye(3)[j] * h
            plus, minus = np.zeros(kernel.T_SIZE), np.zeros(kernel.T_SIZE)
            kernel.terms(m, *(q + e), *w, plus, False)
            kernel.terms(m, *(q - e), *w, minus, False)
            fd = (plus[:kernel.T_VALUES] - minus[:kernel.T_VALUES]) / (2 * h)
            column = T[kernel.T_VALUES * (j + 1):kernel.T_VALUES * (j + 2)]
            np.testing.assert_allclose(column, fd, rtol=1e-6, atol=1e-7)
            kernel.terms(m, *q, *(w + e), plus, False)
            kernel.terms(m, *q, *(w - e), minus, False)
            fd = (plus[kernel.T_C:kernel.T_C + 3] - minus[kernel.T_C:kernel.T_C + 3]) / (2 * h)
            np.testing.assert_allclose(T[kernel.T_DCDW + 3 * j:kernel.T_DCDW + 3 * j + 3], fd, rtol=1e-6, atol=1e-7)


def _worst_drift(env, seed: int) -> float:
    rng = np.random.default_rng(5)
    env.reset(seed=seed)
    worst = 0.0
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 3))
        P, L, scale = env.momentum()
        assert scale > 1.0  # the arm really moves
        worst = max(worst, np.linalg.norm(P) / scale, abs(L) / scale)
        done = terminated or truncated
    return worst


def test_momentum_stays_zero_up_to_rk4_truncation_error(env, tmp_path):
    """Random actions: the drift is RK4's truncation error, so it scales as h⁴ with the MJCF step."""
    worst = _worst_drift(env, 11)
    fine_xml = tmp_path / "fine.xml"
    fine_xml.write_text(open(DEFAULT_XML).read().replace('timestep="0.005"', 'timestep="0.001"'))
    fine = SpaceManipulatorEnv(xml_file=str(fine_xml))  # the same (reference) task as the fixture
    worst_fine = _worst_drift(fine, 11)
    assert worst < 1e-7, worst
    assert 300 < worst / worst_fine < 1000, (worst, worst_fine)  # (5 ms / 1 ms)⁴ = 625


def test_momentum_detects_a_violation(env):
    """The momentum check itself can fail: an external push shows up."""
    set_state(env, np.array([0.3, -0.8, -0.4]), np.array([0.1, 0.0, 0.0]))
    env.data.qvel[0] += 0.01  # base kicked: non-zero momentum
    mujoco.mj_forward(env.model, env.data)
    P, _, scale = env.momentum()
    assert np.linalg.norm(P) / scale > 1e-3
