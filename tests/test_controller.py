"""The computed-torque tick (envs.controller) against the paper's equations written out in numpy."""

from __future__ import annotations

import mujoco
import numpy as np

from conftest import random_bent_q, set_state


def test_one_tick_is_eqs_22_to_29(env):
    rng = np.random.default_rng(0)
    ctl = env.controller
    for _ in range(10):
        q, qdot = random_bent_q(rng), rng.uniform(-0.5, 0.5, 3)
        set_state(env, q, qdot, base_pose=rng.uniform(-1, 1, 3))
        q_d, qdot_d = q + rng.normal(0, 1e-3, 3), qdot + rng.normal(0, 1e-2, 3)
        ctl.q_d, ctl.qdot_d = q_d.tolist(), qdot_d.tolist()
        nu = rng.uniform(-1, 1, 3)
        p_ref, v_ref = rng.uniform(-3, 3, 2), rng.uniform(-0.3, 0.3, 2)
        terms = env.terms()
        J = terms.J_star
        J_pinv = np.linalg.pinv(J)
        hand = env.data.site_xpos[env.dynamics.hand_site, :2]
        v_d = v_ref + ctl.k_e * (p_ref - hand)
        w = J_pinv @ v_d + (np.eye(3) - J_pinv @ J) @ nu  # eq. 22, ν in the null space
        qddot_d = (w - qdot_d) / ctl.dt
        u = qddot_d + ctl.k_v * (qdot_d - qdot) + ctl.k_p * (q_d - q)  # eq. 26
        tau = terms.H_star @ u + terms.c_star  # eq. 24

        ctl.tick(nu.tolist(), (*p_ref, *v_ref))
        np.testing.assert_allclose(env.data.ctrl, tau, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(ctl.qdot_d, w, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(ctl.q_d, q_d + qdot_d * ctl.dt + 0.5 * qddot_d * ctl.dt**2, rtol=1e-12, atol=1e-12)
        # eq. 25: with the base free, MuJoCo's joint acceleration under τ is u
        mujoco.mj_forward(env.model, env.data)
        np.testing.assert_allclose(env.data.qacc[3:], u, rtol=1e-7, atol=1e-7)


def test_reset_starts_at_rest_at_the_current_angles(env):
    set_state(env, np.array([0.3, -0.9, 0.4]), np.array([0.1, 0.2, -0.1]))
    env.controller.reset()
    assert env.controller.q_d == [0.3, -0.9, 0.4] and env.controller.qdot_d == [0.0, 0.0, 0.0]
