"""DME matrix, major axis and eigenvector sensitivity, against brute force and finite differences."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from conftest import random_bent_q, set_state
from dme_reference import attitude_derivative, closed_form_axis_rate, dme_matrix
from reference_dynamics import PlanarReference

from envs import dme


def _G(env) -> np.ndarray:
    """G (eq. 7) from the NumPy reference's reduction of the full model (independent of the kernel)."""
    terms = PlanarReference(env.model).reduction(env.data.qpos, env.data.qvel[3:])
    return dme_matrix(terms.J_star, terms.H_star)


def test_major_axis_is_direction_of_largest_acceleration_per_unit_torque(env):
    """Brute force over unit torques, mapped through eq. 3.

    Eq. 7 describes the torques that realise a hand acceleration with the minimum-norm
    joint acceleration q̈ = J*⁺v̇ (eq. 5), i.e. τ̃ in the range of H*J*⁺. Sample unit
    torques there, map them through v̇ = J* H*⁻¹ τ̃ and find the longest acceleration.
    """
    rng = np.random.default_rng(0)
    for _ in range(5):
        set_state(env, random_bent_q(rng))
        terms = env.terms()
        axis = dme.major_axis(_G(env))
        basis, _ = np.linalg.qr(terms.H_star @ np.linalg.pinv(terms.J_star))  # [3×2] range of H*J*⁺
        torques = rng.normal(size=(20000, 2)) @ basis.T
        torques /= np.linalg.norm(torques, axis=1, keepdims=True)
        accel = torques @ np.linalg.solve(terms.H_star, terms.J_star.T)  # v̇ = J* H*⁻¹ τ̃ (eq. 3)
        best = accel[np.argmax(np.linalg.norm(accel, axis=1))]
        assert np.degrees(dme.axis_deviation(axis.alpha, best)) < 1.0
        # the boundary of the sampled set is the ellipse of eq. 6
        G = _G(env)
        np.testing.assert_allclose(np.einsum("ni,ij,nj->n", accel, G, accel), 1.0, rtol=1e-9)


def test_closed_form_axis_matches_eigh():
    rng = np.random.default_rng(1)
    for _ in range(50):
        A = rng.normal(size=(2, 2))
        G = A @ A.T + 0.1 * np.eye(2)
        axis = dme.major_axis(G)
        w, V = np.linalg.eigh(G)
        assert axis.lam_min == pytest.approx(w[0]) and axis.lam_max == pytest.approx(w[1])
        assert abs(abs(axis.phi @ V[:, 0]) - 1) < 1e-10


def test_axis_deviation_is_an_axis_angle():
    d = np.array([1.0, 0.0])
    assert dme.axis_deviation(np.pi, d) == pytest.approx(0.0, abs=1e-12)
    assert dme.axis_deviation(np.radians(100), d) == pytest.approx(np.radians(80))
    assert dme.axis_deviation(np.radians(-30), d) == pytest.approx(np.radians(30))
    for a in np.linspace(-4, 4, 41):
        assert 0.0 <= dme.axis_deviation(a, np.array([0.6, 0.8])) <= np.pi / 2


def test_dG_analytic_matches_finite_difference(env):
    rng = np.random.default_rng(2)
    h = 1e-6
    for _ in range(5):
        q = random_bent_q(rng)
        set_state(env, q)
        dG = env.axis_sensitivity().dG_dq[1:]  # the kernel's analytic ∂G/∂q_k (inertial frame)
        np.testing.assert_allclose(env.axis_sensitivity().G, _G(env), rtol=1e-10)
        for k in range(3):
            e = np.zeros(3)
            e[k] = h
            set_state(env, q + e)
            Gp = _G(env)
            set_state(env, q - e)
            Gm = _G(env)
            fd = (Gp - Gm) / (2 * h)
            assert np.linalg.norm(fd - dG[k]) / np.linalg.norm(dG[k]) < 1e-5
        set_state(env, q, base_pose=np.array([0, 0, h]))
        Gp = _G(env)
        set_state(env, q, base_pose=np.array([0, 0, -h]))
        Gm = _G(env)
        set_state(env, q)
        dG0 = attitude_derivative(_G(env))
        assert np.linalg.norm((Gp - Gm) / (2 * h) - dG0) / np.linalg.norm(dG0) < 1e-5
        np.testing.assert_allclose(env.axis_sensitivity().dG_dq[0], dG0, rtol=1e-9, atol=1e-12)


def test_eigenvector_sensitivity_matches_closed_form_and_simulated_axis_rate(env):
    """H (eq. 19) predicts α̇ along simulated momentum-conserving motion."""
    rng = np.random.default_rng(3)
    h = env.model.opt.timestep = 1e-3  # a short step for the central difference (this env only)
    for _ in range(5):
        qdot = rng.uniform(-0.5, 0.5, 3)
        set_state(env, random_bent_q(rng), qdot, base_pose=np.array([0.0, 0.0, rng.uniform(-1, 1)]))
        sens = env.axis_sensitivity(gap_damping=0.0)
        # eqs. 8–14 agree with the closed form dα of the 2×2 case
        np.testing.assert_allclose(sens.axis.phi_perp @ sens.dphi_dq, closed_form_axis_rate(sens.G, sens.dG_dq),
                                   rtol=1e-9, atol=1e-12)
        assert sens.axis.phi_perp @ sens.dphi_dq[:, 0] == pytest.approx(1.0)  # ∂α/∂q0 = 1
        alphas = []
        for _ in range(3):
            mujoco.mj_forward(env.model, env.data)
            env.invalidate_caches()
            alphas.append(dme.major_axis(_G(env)).alpha)
            if len(alphas) == 2:
                mid_qdot = env.data.qvel[3:].copy()
                mid_H = env.axis_sensitivity(gap_damping=0.0).H
                mid_axis = env.axis_sensitivity(gap_damping=0.0).axis
            mujoco.mj_step(env.model, env.data)
        fd_rate = dme.wrap_axis(alphas[2] - alphas[0]) / (2 * h)
        phidot = mid_H @ mid_qdot
        assert mid_axis.phi_perp @ phidot == pytest.approx(fd_rate, rel=1e-5, abs=1e-9)
        assert np.linalg.norm(phidot - (mid_axis.phi_perp @ phidot) * mid_axis.phi_perp) < 1e-9  # φ̇ ⟂ φ


def test_isotropic_dme_gives_finite_damped_sensitivity():
    G = 3.0 * np.eye(2)
    dG = np.array([[[1.0, 0.5], [0.5, -1.0]]] * 4)
    sens = dme.eigenvector_sensitivity(G, dG, np.array([0.1, 0.2, 0.3]), gap_damping=1e-3)
    assert np.all(np.isfinite(sens.H)) and np.all(np.isfinite(sens.dalpha_dq))
    near = dme.eigenvector_sensitivity(G + np.diag([1e-9, 0]), dG, np.zeros(3), gap_damping=1e-3)
    assert np.all(np.abs(near.dalpha_dq) < 1e3)
    with np.errstate(all="raise"):
        dme.eigenvector_sensitivity(np.zeros((2, 2)), dG, np.zeros(3))
