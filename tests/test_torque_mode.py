"""The ``torque`` action mode: the joint torque held open loop, measured against a plain MuJoCo loop; the default
mode unchanged; the scale, the limit, and refusals."""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import envs  # noqa: F401
from envs.settings import DEFAULT_XML


def _make(**kwargs):
    return gym.make("envs:SpaceManipulator-v0", **kwargs)


def _min_jerk(t: float, T: float) -> float:
    s = min(max(t / T, 0.0), 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def _plain_mujoco(q0, target, torques, duration=10.0, tick=0.005, ticks_per_step=20):
    """The torques [n, 3] held over agent steps of ``ticks_per_step`` MuJoCo steps each, from rest at ``q0``:
    per step ∫Σ|τ|dt (of ``actuator_force``) and qpos, and the hand's distance to the minimum-jerk line [m]
    at every tick's end; the MJCF and MuJoCo's own functions only."""
    model = mujoco.MjModel.from_xml_path(DEFAULT_XML)
    data = mujoco.MjData(model)
    data.qpos[3:] = q0
    mujoco.mj_forward(model, data)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "hand")
    start = data.site_xpos[site, :2].copy()
    out, tick_count = [], 0
    for tau in torques:
        data.ctrl[:] = tau
        total, errors = 0.0, []
        for _ in range(ticks_per_step):
            mujoco.mj_step(model, data)
            tick_count += 1
            total += np.abs(data.actuator_force).sum() * tick
            ref = start + (target - start) * _min_jerk(tick_count * tick, duration)
            errors.append(float(np.hypot(*(data.site_xpos[site, :2] - ref))))
        out.append((total, data.qpos.copy(), max(errors)))
    return out


def test_torque_mode_is_mujocos_open_loop():
    """Random torques through the env's torque mode are MuJoCo's own loop: the same states, torque integral and
    hand error at every step, the action scaled by ``torque_scale`` (1000 N·m per unit)."""
    env = _make(task="random", action_mode="torque")
    env.reset(seed=3)
    base = env.unwrapped
    q0, target = base.task.q0.copy(), base.task.target.copy()
    rng = np.random.default_rng(0)
    torques = rng.uniform(-3, 3, (30, 3))  # N·m: small, so the hand stays near the line for a while
    reference = _plain_mujoco(q0, target, torques)
    for tau, (torque, qpos, max_error) in zip(torques, reference):
        _, _, terminated, _, info = env.step(tau / 1000.0)
        assert info["torque_integral"] == pytest.approx(torque, rel=1e-12, abs=1e-12)
        np.testing.assert_allclose(base.data.qpos, qpos, rtol=0, atol=1e-12)
        assert info["max_hand_error_step"] == pytest.approx(max_error, abs=1e-10)  # the kernel's closed-form hand
        np.testing.assert_array_equal(info["nu"], 0.0)
        if terminated:
            break


def test_one_unit_of_action_is_the_torque_limit():
    env = _make(action_mode="torque", torque_limit=20.0)
    env.reset()
    _, _, _, _, info = env.step(np.array([1.0, -0.5, 2.0]))
    np.testing.assert_allclose(info["tau"], [20.0, -10.0, 20.0], rtol=1e-12)
    assert info["action_clipped"] and info["peak_torque"] == pytest.approx(20.0)
    assert info["saturated_ticks"] == env.unwrapped.settings.n_ticks


def test_the_default_mode_is_the_env_without_the_setting_bit_for_bit():
    a, b = _make(task="random"), _make(task="random", action_mode="null_speed", torque_scale=5.0)
    for env in (a, b):
        env.reset(seed=11)
    rng = np.random.default_rng(1)
    for _ in range(100):
        action = rng.uniform(-1, 1, 3).astype(np.float32)
        oa, ra, ta, ua, ia = a.step(action)
        ob, rb, tb, ub, ib = b.step(action)
        np.testing.assert_array_equal(oa, ob)
        assert (ra, ta, ua, ia["torque_integral"]) == (rb, tb, ub, ib["torque_integral"])
        if ta or ua:
            break


def test_task_keys_do_not_depend_on_the_action_mode():
    from policies.optimal.cache import task_key

    keys = set()
    for kwargs in ({}, {"action_mode": "torque"}, {"action_mode": "torque", "torque_scale": 50.0}):
        env = _make(task="random", **kwargs)
        env.reset(seed=1000)
        keys.add(task_key(env, "nominal"))
    assert len(keys) == 1


@pytest.mark.parametrize("kwargs, match", [({"action_mode": "torques"}, "action_mode"),
                                           ({"action_mode": "torque", "torque_scale": 0.0}, "torque_scale"),
                                           ({"action_mode": "torque", "torque_scale": math.inf}, "torque_scale"),
                                           ({"action_mode": "torque", "controller_model": "estimated"},
                                            "estimated")])
def test_bad_settings_are_refused_in_one_line(kwargs, match):
    with pytest.raises(ValueError, match=match) as err:
        _make(**kwargs)
    assert len(str(err.value).splitlines()) == 1


def test_the_limit_policy_acts_in_torque_mode_only():
    from policies import make_policy

    policy = make_policy("limit")
    assert policy.env_kwargs == {"action_mode": "torque"}
    env = _make()
    env.reset()
    with pytest.raises(ValueError, match="torque"):
        policy.reset(env)
    with pytest.raises(ValueError, match="unknown limit problem"):
        make_policy("limit:tubes")


def test_a_task_missing_from_the_limit_cache_is_a_key_error(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    from policies.limit.policy import LimitPolicy

    env = _make(task="random", action_mode="torque")
    env.reset(seed=123)  # a validation seed: never in the shipped cache
    with pytest.raises(KeyError, match="not in the limit cache"):
        LimitPolicy().reset(env)
