"""The computed-torque tick (the kernel's, on MuJoCo's state) against the paper's equations in numpy on
the tests' NumPy reduction of the full 6-dof model (``reference_dynamics``)."""

from __future__ import annotations

import mujoco
import numpy as np
from conftest import random_bent_q, set_state
from reference_dynamics import PlanarReference

from envs import kernel, rules


def _line_through(p_ref: np.ndarray, v_ref: np.ndarray, step: int, env) -> tuple[np.ndarray, np.ndarray]:
    """(start, delta) of a task line whose reference at agent step ``step`` is (p_ref, v_ref)."""
    s, ds = rules.min_jerk(step * env.settings.agent_dt, env.settings.duration)
    delta = v_ref / ds
    return p_ref - delta * s, delta


def test_one_tick_is_eqs_22_to_29(env):
    rng = np.random.default_rng(0)
    ctl = env.controller
    reference = PlanarReference(env.model)
    s = env.settings
    T = np.zeros(kernel.T_VALUES)
    for _ in range(10):
        q, qdot = random_bent_q(rng), rng.uniform(-0.5, 0.5, 3)
        set_state(env, q, qdot, base_pose=rng.uniform(-1, 1, 3))
        q_d, qdot_d = q + rng.normal(0, 1e-3, 3), qdot + rng.normal(0, 1e-2, 3)
        nu = rng.uniform(-1, 1, 3)
        p_ref, v_ref = rng.uniform(-3, 3, 2), rng.uniform(-0.3, 0.3, 2)
        step = 37
        start, delta = _line_through(p_ref, v_ref, step, env)
        ctl.reset(start, delta)
        c = ctl.state
        c["q_d"][0], c["qdot_d"][0], c["nu_prev"][0], c["nu_new"][0], c["step"][0] = q_d, qdot_d, nu, nu, step
        terms = reference.reduction(env.data.qpos, env.data.qvel[3:])
        J = terms.J_star
        J_pinv = np.linalg.pinv(J)
        hand = env.data.site_xpos[env.hand_site, :2]
        v_d = v_ref + s.k_e * (p_ref - hand)
        w = J_pinv @ v_d + (np.eye(3) - J_pinv @ J) @ nu  # eq. 22, ν in the null space
        qddot_d = (w - qdot_d) / s.control_dt
        u = qddot_d + s.k_v * (qdot_d - qdot) + s.k_p * (q_d - q)  # eq. 26
        tau = terms.H_star @ u + terms.c_star  # eq. 24

        assert kernel.control_tick(env.controller_model, env.loop, c, 0, env.data.qpos, env.data.qvel, env.data.ctrl,
                                   env.data.actuator_force, env.data.warning.number, T)
        np.testing.assert_allclose(env.data.ctrl, tau, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(ctl.qdot_d, w, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(ctl.q_d, q_d + qdot_d * s.control_dt + 0.5 * qddot_d * s.control_dt**2,
                                   rtol=1e-12, atol=1e-12)
        # eq. 25: with the base free, MuJoCo's joint acceleration under τ is u
        mujoco.mj_forward(env.model, env.data)
        np.testing.assert_allclose(env.data.qacc[3:], u, rtol=1e-7, atol=1e-7)


def test_compiled_step_equals_the_python_loop_of_the_same_calls():
    """The controller's one compiled call per agent step (MuJoCo's C mj_step inside) and its Python loop of
    ``kernel.control_tick`` and ``mujoco.mj_step`` give the same episode, bit for bit."""
    from envs.space_manipulator import SpaceManipulatorEnv

    infos = []
    for compiled in (True, False):
        env = SpaceManipulatorEnv(task="random")
        env.controller = type(env.controller)(env.model, env.data, env.controller_model, env.loop, env.n_substeps,
                                              compiled=compiled)
        assert (env.controller._addresses is not None) == compiled
        env.reset(seed=5)
        rng = np.random.default_rng(1)
        for _ in range(env.n_steps):
            _, _, terminated, truncated, info = env.step(rng.uniform(-1, 1, 3))
        infos.append(info)
    assert infos[0]["episode_torque"] == infos[1]["episode_torque"] and infos[0]["success"] == infos[1]["success"]
    np.testing.assert_array_equal(infos[0]["tau"], infos[1]["tau"])


def test_reset_starts_at_rest_at_the_current_angles(env):
    set_state(env, np.array([0.3, -0.9, 0.4]), np.array([0.1, 0.2, -0.1]))
    env.controller.reset(np.zeros(2), np.ones(2))
    np.testing.assert_array_equal(env.controller.q_d, [0.3, -0.9, 0.4])
    np.testing.assert_array_equal(env.controller.qdot_d, [0.0, 0.0, 0.0])
