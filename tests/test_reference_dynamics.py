"""The tests' NumPy reference (``reference_dynamics``) against MuJoCo's own functions: mj_fullM, qfrc_bias and
qacc of mj_forward, mj_jacBodyCom and mj_jac, mj_subtreeCoM and the momentum of mj_subtreeVel."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from reference_dynamics import PlanarReference, controller_damping, controller_pinv, damped_pinv

from envs.rules import SINGULAR_DAMPING, SINGULAR_SIGMA
from envs.settings import DEFAULT_XML
from envs.space_manipulator import SpaceManipulatorEnv


def _model(kind: str) -> mujoco.MjModel:
    """The MJCF's robot, or the plant of an episode with a payload and drawn mass and inertia ratios."""
    if kind == "mjcf":
        return mujoco.MjModel.from_xml_path(DEFAULT_XML)
    env = SpaceManipulatorEnv(payload_mass=80.0, mass_ratio_range=(0.7, 1.3), inertia_ratio_range=(0.7, 1.3))
    env.reset(seed=3)
    assert env.model.body_mass[-1] == 80.0
    return env.model


def _states(model: mujoco.MjModel, seed: int, n: int):
    """``n`` random states (base pose, joint angles, all six rates, motor torques), forwarded by MuJoCo."""
    rng = np.random.default_rng(seed)
    data = mujoco.MjData(model)
    for _ in range(n):
        data.qpos[:] = np.r_[rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi), rng.uniform(-2.5, 2.5, 3)]
        data.qvel[:] = rng.uniform(-1, 1, 6)
        data.ctrl[:] = rng.uniform(-100, 100, 3)
        mujoco.mj_forward(model, data)
        yield data


def _full_M(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    M = np.zeros((6, 6))
    mujoco.mj_fullM(model, data, M)
    return M


@pytest.mark.parametrize("kind", ["mjcf", "loaded"])
def test_mass_matrix_bias_and_accelerations_equal_mujocos(kind):
    """M (Lagrange, from the CoM Jacobians), c (Christoffel symbols) and q̈ (np.linalg.solve) against mj_fullM,
    qfrc_bias and mj_forward's qacc, at states with every rate free (not only zero momentum)."""
    model = _model(kind)
    reference = PlanarReference(model)
    for data in _states(model, 0, 20):
        q, v = data.qpos.copy(), data.qvel.copy()
        M = _full_M(model, data)
        np.testing.assert_allclose(reference.mass_matrix(q), M, rtol=0, atol=1e-12 * np.abs(M).max())
        np.testing.assert_allclose(reference.bias(q, v), data.qfrc_bias, rtol=0, atol=1e-9)
        np.testing.assert_allclose(reference.accelerations(q, v, data.ctrl), data.qacc, rtol=0, atol=1e-11)


@pytest.mark.parametrize("kind", ["mjcf", "loaded"])
def test_positions_and_jacobians_equal_mujocos(kind):
    """Centres of mass (xipos, mj_subtreeCoM), their Jacobians (mj_jacBodyCom, linear and angular), the hand
    (site_xpos, mj_jac at the site)."""
    model = _model(kind)
    reference = PlanarReference(model)
    hand_site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "hand")
    jacp, jacr = np.zeros((3, 6)), np.zeros((3, 6))
    for data in _states(model, 1, 10):
        q = data.qpos.copy()
        np.testing.assert_allclose(reference.com_positions(q)[1:], data.xipos[1:, :2], rtol=0, atol=1e-12)
        np.testing.assert_allclose(reference.system_com(q), data.subtree_com[1, :2], rtol=0, atol=1e-12)
        J = reference.com_jacobians(q)
        for b in range(1, model.nbody):
            mujoco.mj_jacBodyCom(model, data, jacp, jacr, b)
            np.testing.assert_allclose(J[b], jacp[:2], rtol=0, atol=1e-12)
            np.testing.assert_allclose(reference.body_masks[b], jacr[2], rtol=0, atol=0)
            assert not jacp[2].any() and not jacr[:2].any()  # the motion is planar
        p, J_hand, _ = reference.hand(q)
        np.testing.assert_allclose(p, data.site_xpos[hand_site, :2], rtol=0, atol=1e-12)
        mujoco.mj_jac(model, data, jacp, None, data.site_xpos[hand_site], model.site_bodyid[hand_site])
        np.testing.assert_allclose(J_hand, jacp[:2], rtol=0, atol=1e-12)


def test_derivatives_equal_central_differences_of_mujocos_mass_matrix_and_hand_jacobian():
    """∂M/∂q̃ and ∂J_hand/∂q̃ (exact, from the planar second derivatives) against central differences of
    mj_fullM and mj_jacSite."""
    model = mujoco.MjModel.from_xml_path(DEFAULT_XML)
    reference = PlanarReference(model)
    hand_site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "hand")
    probe = mujoco.MjData(model)
    h = 1e-6

    def mujoco_terms(qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        probe.qpos[:] = qpos
        mujoco.mj_forward(model, probe)
        jac = np.zeros((3, 6))
        mujoco.mj_jacSite(model, probe, jac, None, hand_site)
        return _full_M(model, probe), jac[:2]

    for data in _states(model, 2, 5):
        q = data.qpos.copy()
        _, dM = reference.mass_matrix(q, derivative=True)
        _, _, dJ = reference.hand(q)
        for k in range(6):
            e = np.eye(6)[k] * h
            (Mp, Jp), (Mm, Jm) = mujoco_terms(q + e), mujoco_terms(q - e)
            np.testing.assert_allclose(dM[k], (Mp - Mm) / (2 * h), rtol=0, atol=1e-5)
            np.testing.assert_allclose(dJ[k], (Jp - Jm) / (2 * h), rtol=0, atol=1e-8)


@pytest.mark.parametrize("kind", ["mjcf", "loaded"])
def test_zero_momentum_and_momentum_equal_mujocos(kind):
    """The reference's linear and angular momentum equal MuJoCo's (mj_subtreeVel: total mass × subtree_linvel,
    subtree_angmom about the centre of mass), and its zero-momentum base rates give MuJoCo zero momentum."""
    model = _model(kind)
    reference = PlanarReference(model)
    total = model.body_mass.sum()
    jacp = np.zeros((3, 6))
    for data in _states(model, 3, 10):
        q = data.qpos.copy()
        mujoco.mj_subtreeVel(model, data)
        P, L = reference.momentum(q, data.qvel)
        np.testing.assert_allclose(P, total * data.subtree_linvel[1, :2], rtol=1e-12, atol=1e-9)
        assert L == pytest.approx(data.subtree_angmom[1, 2], rel=1e-12, abs=1e-9)
        assert np.hypot(*P) > 10.0  # these rates do carry momentum
        data.qvel[:] = reference.zero_momentum_velocity(q, data.qvel[3:])
        mujoco.mj_forward(model, data)
        mujoco.mj_subtreeVel(model, data)
        speeds = []
        for b in range(1, model.nbody):
            mujoco.mj_jacBodyCom(model, data, jacp, None, b)
            speeds.append(np.linalg.norm(jacp @ data.qvel))
        scale = total * max(speeds)  # mass × the fastest centre of mass's speed [kg·m/s]
        assert np.abs(data.subtree_linvel[1, :2]).max() * total < 1e-12 * scale
        assert abs(data.subtree_angmom[1, 2]) < 1e-11 * scale
        P, L = reference.momentum(q, data.qvel)
        assert np.abs(P).max() < 1e-12 * scale and abs(L) < 1e-11 * scale


@pytest.mark.parametrize("kind", ["mjcf", "loaded"])
def test_reduction_gives_mujocos_free_base_response(kind):
    """At zero momentum, τ = H* u + c* makes MuJoCo's joint accelerations u (no force on the base),
    J* q̇ is MuJoCo's hand velocity and F q̇ its attitude rate."""
    model = _model(kind)
    reference = PlanarReference(model)
    hand_site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "hand")
    rng = np.random.default_rng(4)
    jac = np.zeros((3, 6))
    for data in _states(model, 5, 10):
        q, qdot = data.qpos.copy(), data.qvel[3:].copy()
        data.qvel[:] = reference.zero_momentum_velocity(q, qdot)
        terms = reference.reduction(q, qdot)
        np.testing.assert_allclose(terms.H_star, terms.H_star.T, rtol=0, atol=1e-12 * np.abs(terms.H_star).max())
        u = rng.uniform(-1, 1, 3)
        data.ctrl[:] = terms.H_star @ u + terms.c_star
        mujoco.mj_forward(model, data)
        np.testing.assert_allclose(data.qacc[3:], u, rtol=0, atol=1e-11)
        mujoco.mj_jacSite(model, data, jac, None, hand_site)
        np.testing.assert_allclose(terms.J_star @ qdot, jac[:2] @ data.qvel, rtol=0, atol=1e-12)
        assert terms.F @ qdot == pytest.approx(data.qvel[2], rel=1e-12, abs=1e-15)


def test_damped_pinv_is_numpys_pinv_undamped_and_the_damped_least_squares_inverse():
    rng = np.random.default_rng(6)
    for _ in range(20):
        A = rng.normal(size=(2, 3))
        np.testing.assert_allclose(damped_pinv(A, 0.0), np.linalg.pinv(A), rtol=1e-12, atol=1e-14)
        mu = rng.uniform(0.01, 1.0)
        np.testing.assert_allclose(damped_pinv(A, mu), A.T @ np.linalg.inv(A @ A.T + mu**2 * np.eye(2)),
                                   rtol=1e-12, atol=1e-14)


def test_controller_damping_is_zero_above_the_threshold_and_grows_below_it():
    U, _, Vt = np.linalg.svd(np.random.default_rng(7).normal(size=(2, 3)))
    for sigma_min, mu in ((2.0 * SINGULAR_SIGMA, 0.0), (1.001 * SINGULAR_SIGMA, 0.0),
                          (0.999 * SINGULAR_SIGMA, np.sqrt(1 - 0.999**2) * SINGULAR_DAMPING),
                          (0.6 * SINGULAR_SIGMA, 0.8 * SINGULAR_DAMPING), (0.0, SINGULAR_DAMPING)):
        J = U @ np.diag([3.0, sigma_min]) @ Vt[:2]
        assert controller_damping(J) == pytest.approx(mu, rel=1e-9, abs=1e-12)
        np.testing.assert_allclose(controller_pinv(J), damped_pinv(J, mu), rtol=1e-12, atol=1e-12)
