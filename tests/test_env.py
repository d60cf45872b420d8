"""SpaceManipulator-v0: API, determinism, tracking, reward bookkeeping, rendering.

Bad input (configuration, models, reset options, actions) is refused in ``test_hardening.py``.
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import envs
from envs.settings import DEFAULT_XML
from envs.space_manipulator import SpaceManipulatorEnv


def _episode(env: gym.Env, actions, seed=0, options=None):
    obs, _ = env.reset(seed=seed, options=options)
    trace = [obs]
    infos = []
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        trace.append(obs)
        infos.append((reward, info))
        if terminated or truncated:
            break
    return np.array(trace), infos


def test_registration():
    assert envs.ENV_ID in gym.registry
    env = gym.make("envs:SpaceManipulator-v0", task="random")
    assert isinstance(env.unwrapped, SpaceManipulatorEnv)
    assert env.unwrapped.model.nv == 6 and env.unwrapped.data.qpos.shape == (6,)
    env.close()


def test_check_env_passes_without_warnings():
    env = SpaceManipulatorEnv(task="random")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    assert not [str(w.message) for w in caught]


def test_same_seed_same_episode():
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (30, 3))
    a = _episode(SpaceManipulatorEnv(task="random"), actions, seed=7)
    b = _episode(SpaceManipulatorEnv(task="random"), actions, seed=7)
    c = _episode(SpaceManipulatorEnv(task="random"), actions, seed=8)
    np.testing.assert_array_equal(a[0], b[0])
    assert [i["torque_integral"] for _, i in a[1]] == [i["torque_integral"] for _, i in b[1]]
    assert a[0].shape != c[0].shape or not np.array_equal(a[0], c[0])


def test_zero_action_tracks_reference_task():
    env = SpaceManipulatorEnv()
    _, infos = _episode(env, [np.zeros(3)] * env.n_steps)
    final = infos[-1][1]
    assert final["success"] and not final["diverged"]
    assert final["max_hand_error"] < 0.01
    assert final["final_hand_error"] < 0.01
    np.testing.assert_allclose(env.hand_position(), env.task.target, atol=0.01)
    # reference task: the hand moves by (−1.2, +0.7) m
    np.testing.assert_allclose(env.task.target - env.task.start, [-1.2, 0.7], atol=1e-12)
    assert final["episode_torque"] == pytest.approx(sum(i["torque_integral"] for _, i in infos))
    assert final["episode_torque_l2"] <= final["episode_torque"]


def test_reward_is_sum_of_terms():
    env = SpaceManipulatorEnv(task="random")
    rng = np.random.default_rng(1)
    _, infos = _episode(env, rng.uniform(-1, 1, (200, 3)), seed=3)
    for reward, info in infos:
        assert reward == pytest.approx(info["reward_torque"] + info["reward_tracking"] + info["reward_failure"])
        assert info["reward_torque"] == pytest.approx(-env.settings.torque_weight * info["torque_integral"])
        for key in ("tau", "hand_error", "dme_deviation", "torque_integral"):
            assert key in info
        assert 0.0 <= info["dme_deviation"] <= np.pi / 2 or info["diverged"]


def test_episode_ends_at_duration():
    env = SpaceManipulatorEnv(duration=1.0)
    env.reset()
    for k in range(10):
        _, _, terminated, truncated, info = env.step(np.zeros(3))
    assert truncated and not terminated and info["t"] == pytest.approx(1.0)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(3))


def test_random_tasks_are_seeded_and_in_range():
    env = SpaceManipulatorEnv(task="random")
    seen = []
    for seed in range(20):
        env.reset(seed=seed)
        d = np.linalg.norm(env.task.displacement)
        assert 0.5 <= d <= 2.0
        seen.append(env.task.target.copy())
    env.reset(seed=3)
    np.testing.assert_array_equal(env.task.target, seen[3])
    assert len({tuple(np.round(t, 6)) for t in seen}) == 20


def test_reset_options_override_task():
    env = SpaceManipulatorEnv()
    env.reset(options={"q0": [0.2, -0.9, -0.5], "displacement": [0.5, 0.5]})
    np.testing.assert_allclose(env.data.qpos[3:], [0.2, -0.9, -0.5])
    np.testing.assert_allclose(env.task.target - env.task.start, [0.5, 0.5])
    target = env.task.start + np.array([-0.3, 0.4])
    env.reset(options={"target": target})
    np.testing.assert_allclose(env.task.target, target)


def test_large_action_is_clipped():
    env = SpaceManipulatorEnv()
    env.reset()
    _, _, _, _, info = env.step(np.array([5.0, -5.0, 0.0]))
    assert info["action_clipped"]
    np.testing.assert_allclose(info["nu"], [env.settings.nu_max, -env.settings.nu_max, 0.0])
    _, _, _, _, info = env.step(np.array([0.5, -0.5, 0.0]))
    assert not info["action_clipped"]


def test_alternative_mjcf_is_read_not_assumed(tmp_path):
    heavy = tmp_path / "heavy.xml"
    heavy.write_text(open(DEFAULT_XML).read().replace('mass="2000"', 'mass="4000"'))
    env = SpaceManipulatorEnv(xml_file=str(heavy))
    assert env.params.masses[0] == 4000
    env.reset()
    _, _, _, _, info = env.step(np.zeros(3))
    assert np.isfinite(info["torque_integral"])


def test_rgb_array_frame_is_not_blank():
    env = SpaceManipulatorEnv(render_mode="rgb_array", width=160, height=120)
    env.reset()
    env.step(np.zeros(3))
    frame = env.render()
    env.close()
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    assert frame.std() > 5.0  # not a flat colour
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 20


def test_physics_report_prints_torque_and_drift(capsys):
    from envs.__main__ import main

    assert main(["--episodes", "1"]) == 0
    out = capsys.readouterr().out
    torque = float(out.split("episode_torque ")[1].split()[0])
    drift = float(out.split("linear ")[1].split(",")[0])
    assert torque == pytest.approx(184.62, abs=0.01)  # the pinv row of the README
    assert drift < 1e-6  # RK4 at 5 ms: ~1e-8 on these two random-action episodes
