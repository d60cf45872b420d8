"""``torque_limit``: inf is the env bit for bit; under a limit MuJoCo never applies more, the controller
saturates at it, ``info`` counts it, and the twin clips as the env does."""

from __future__ import annotations

import math
import subprocess
import sys

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from envs.settings import EnvSettings
from envs.twin import Twin
from evaluate.rollout import run_episode
from policies import PseudoInverse
from tests.test_pins import PIN, REFERENCE_TORQUE
from tests.test_train_cli import _refusal


def _infos(**kwargs) -> list[dict]:
    env = gym.make("envs:SpaceManipulator-v0", task="reference", **kwargs)
    policy = PseudoInverse()
    obs, _ = env.reset()
    policy.reset(env)
    infos, done = [], False
    while not done:
        obs, _, terminated, truncated, info = env.step(policy.predict(obs)[0])
        infos.append(info)
        done = terminated or truncated
    return infos


def test_no_limit_is_the_env_without_the_setting_bit_for_bit():
    plain, unlimited = _infos(), _infos(torque_limit=math.inf)
    assert len(plain) == len(unlimited) == 100
    for a, b in zip(plain, unlimited):
        assert a.keys() == b.keys()
        for key in a:
            assert np.array_equal(a[key], b[key]), key
    final = unlimited[-1]
    assert final["episode_torque"] == pytest.approx(REFERENCE_TORQUE["pinv"], abs=PIN)
    assert final["saturated_fraction"] == 0.0 and all(i["saturated_ticks"] == 0 for i in unlimited)
    # pinv's per-tick peak on the reference task (the board's reason for its limits)
    assert final["episode_peak_torque"] == max(i["peak_torque"] for i in unlimited) == pytest.approx(25.0, abs=0.01)
    env = gym.make("envs:SpaceManipulator-v0").unwrapped
    assert not env.model.actuator_forcelimited.any()  # the MJCF's model as compiled


def test_under_a_limit_no_tick_applies_more_and_the_info_counts_every_tick(monkeypatch):
    """Every tick's MuJoCo ``actuator_force``, seen by stepping MuJoCo tick by tick (the controller's
    Python loop), stays within 20 N·m; the info's peak and saturated ticks are those ticks'."""
    env = gym.make("envs:SpaceManipulator-v0", task="reference", torque_limit=20.0).unwrapped
    assert env.model.actuator_forcelimited.all() and np.array_equal(env.model.actuator_forcerange,
                                                                    [[-20.0, 20.0]] * 3)
    forces: list[np.ndarray] = []
    step = mujoco.mj_step

    def recording_step(model, data, nstep=1):
        step(model, data, nstep)
        forces.append(data.actuator_force.copy())

    monkeypatch.setattr(mujoco, "mj_step", recording_step)
    env.controller._addresses = None  # the Python loop of ticks, one mj_step call each
    policy = PseudoInverse()
    obs, _ = env.reset()
    policy.reset(env)
    done, peaks, saturated, torque = False, [], 0, 0.0
    while not done:
        before = len(forces)
        obs, _, terminated, truncated, info = env.step(policy.predict(obs)[0])
        tick = np.abs(np.array(forces[before:]))
        assert len(tick) == info["saturated_ticks"] + (tick.max(1) < 20.0).sum()  # every tick counted once
        assert info["peak_torque"] == tick.max()
        assert info["saturated_ticks"] == (tick.max(1) >= 20.0).sum()
        assert info["torque_integral"] == pytest.approx(tick.sum() * env.settings.control_dt, rel=1e-12)
        peaks.append(info["peak_torque"])
        saturated += info["saturated_ticks"]
        torque += tick.sum() * env.settings.control_dt
        done = terminated or truncated
    applied = np.abs(np.array(forces))
    assert applied.max() == 20.0  # saturated, never beyond
    assert info["episode_peak_torque"] == max(peaks) == 20.0
    assert info["saturated_fraction"] == pytest.approx(saturated / len(forces)) and saturated > 0
    assert info["episode_torque"] == pytest.approx(torque, rel=1e-12)  # MuJoCo's, clipped


def test_saturation_counts_below_pinvs_peak_only():
    below, above = _infos(torque_limit=24.0)[-1], _infos(torque_limit=(30.0, 30.0, 26.0))[-1]
    assert below["saturated_fraction"] > 0 and below["episode_peak_torque"] == 24.0
    assert above["saturated_fraction"] == 0.0
    assert above["episode_torque"] == pytest.approx(REFERENCE_TORQUE["pinv"], abs=PIN)  # nothing clipped


@pytest.mark.parametrize("value", [-1.0, 0.0, math.nan, "20", (10.0, 20.0), (10.0, -1.0, 5.0), True])
def test_bad_limits_are_refused_in_one_line(value):
    with pytest.raises(ValueError, match="torque_limit must be a positive number") as err:
        EnvSettings(torque_limit=value)
    assert "\n" not in str(err.value)


def test_limits_normalize():
    assert EnvSettings(torque_limit=[20, 20, 20]).torque_limit == 20.0
    assert EnvSettings(torque_limit=[20, 30, 40]).torque_limit == (20.0, 30.0, 40.0)
    # the unlimited MJCF robot's optimum is the nominal one's: a limit stays out of the nominal task key
    assert "torque_limit" not in EnvSettings().rollout_dict()
    assert EnvSettings(torque_limit=20.0).nominal() == EnvSettings()


def test_the_training_cli_refuses_a_bad_limit():
    err, _ = _refusal(["--env-kwargs", "torque_limit:-1"])
    assert err.count("\n") == 1 and "torque_limit must be a positive number" in err, err


def test_the_twin_clips_as_the_env_but_keeps_ideal_tracking():
    """One tick per agent step, so each step's τ is its tick's: the limited twin's τ is the unlimited one's
    clipped, and its torque Σ min(|τᵢ|, 20)·Δt, since under ideal tracking the joints stay on q_d either way.
    The plant does not: saturated, it lags q_d, so the twin's torque is not MuJoCo's under a limit (pinv on
    the reference task at 24 N·m: the twin 184.1 N·m·s, MuJoCo 457.6 and failed)."""
    base = EnvSettings(task="reference", control_dt=0.1)
    twins = Twin(base), Twin(base.replace(torque_limit=20.0))
    tasks = twins[0].tasks_from_seeds([None])
    states = [twin.reset(tasks) for twin in twins]
    clipped = 0
    for _ in range(base.n_steps):
        free, limited = (twin.step(s, tasks, np.zeros((1, 3))) for twin, s in zip(twins, states))
        np.testing.assert_array_equal(limited.tau, np.clip(free.tau, -20.0, 20.0))
        assert limited.torque[0] == pytest.approx(np.minimum(np.abs(free.tau), 20.0).sum() * 0.1, rel=1e-12)
        clipped += int((np.abs(free.tau) > 20.0).any())
        np.testing.assert_array_equal(states[0]["q"], states[1]["q"])
    assert clipped > 0


def test_the_board_pairs_each_limit_with_pinv_at_that_limit():
    from evaluate.torque_limits import aggregate

    def row(variant, policy, seed, torque, success=True, peak=10.0):
        return {"variant": variant, "policy": policy, "task": "random", "seed": seed, "status": "ok",
                "success": success, "episode_torque": torque, "max_hand_error": 1e-4, "episode_peak_torque": peak,
                "saturated_fraction": 0.0}

    rows = [row("inf", "pinv", 1, 100.0), row("inf", "pinv", 2, 200.0), row("inf", "rns", 1, 50.0),
            row("inf", "rns", 2, 100.0, peak=40.0), row("20N·m", "pinv", 1, 80.0, success=False),
            row("20N·m", "pinv", 2, 160.0), row("20N·m", "rns", 1, 60.0), row("20N·m", "rns", 2, 120.0)]
    table = {(r["variant"], r["policy"]): r for r in aggregate(rows, ["pinv", "rns"], [math.inf, 20.0])}
    assert table["inf", "rns"]["ratio_to_pinv"] == 0.5 and table["inf", "rns"]["peak_torque"] == 40.0
    assert table["20N·m", "rns"]["ratio_to_pinv"] == 0.75 and table["20N·m", "rns"]["paired_tasks"] == 1
    assert table["20N·m", "pinv"]["successes"] == 1 and table["20N·m", "rns"]["torque_median"] == 90.0
