"""The limit OCP (policies.limit): its model against MuJoCo per tick, its solutions replayed in MuJoCo."""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest

ca = pytest.importorskip("casadi")

import envs  # noqa: E402,F401
from envs.dynamics import Plant, PlantError  # noqa: E402
from envs.settings import DEFAULT_XML  # noqa: E402
from policies.limit.model import FreeFloatingModel, hand_site  # noqa: E402
from policies.limit.ocp import LimitConfig, solve_task  # noqa: E402
from policies.limit.replay import replay_torques  # noqa: E402


def _random_states(rng: np.random.Generator, n: int):
    for _ in range(n):
        yield rng.uniform(-3, 3, 6), rng.uniform(-1.5, 1.5, 6), rng.uniform(-200, 200, 3)


@pytest.fixture(scope="module", params=[0.0, 7.5], ids=["unloaded", "payload"])
def plant(request):
    model = mujoco.MjModel.from_xml_path(DEFAULT_XML)
    data = mujoco.MjData(model)
    Plant(model).apply(PlantError(payload_mass=request.param, mass_ratios=(1.1, 0.9, 1.05, 1.2)), data)
    mujoco.mj_resetData(model, data)
    return model, data, FreeFloatingModel.from_model(model)


def test_qacc_and_hand_match_mujoco(plant):
    model, data, fm = plant
    for q, qd, tau in _random_states(np.random.default_rng(0), 20):
        data.qpos[:], data.qvel[:], data.ctrl[:] = q, qd, tau
        mujoco.mj_forward(model, data)
        np.testing.assert_allclose(np.array(fm.qacc(q, qd, tau)).ravel(), data.qacc, rtol=0, atol=1e-10)
        np.testing.assert_allclose(np.array(fm.hand(q)).ravel(), data.site_xpos[hand_site(model), :2], atol=1e-12)
        # the virtual-work residual is the Lagrangian's M q̈ + h − Bτ: zero at MuJoCo's q̈
        assert np.abs(np.array(fm.residual(q, qd, data.qacc, tau))).max() < 1e-8


def test_rk4_tick_matches_mj_step(plant):
    model, data, fm = plant
    step = fm.step(model.opt.timestep)
    for q, qd, tau in _random_states(np.random.default_rng(1), 10):
        data.qpos[:], data.qvel[:], data.ctrl[:] = q, qd, tau
        mujoco.mj_step(model, data)
        np.testing.assert_allclose(np.array(step(np.r_[q, qd], tau)).ravel(), np.r_[data.qpos, data.qvel], atol=1e-10)


def test_rk4_stages_satisfy_the_lifted_constraints(plant):
    """The OCP's lifted RK4 (stage accelerations bound by eq. 1's residual) holds at the explicit step's values."""
    _, _, fm = plant
    h = 0.05
    x = np.r_[0.1, -0.2, 0.3, 0.26, -0.79, -0.35, 0.01, 0.02, -0.03, 0.2, -0.1, 0.3]
    tau = np.array([20.0, -5.0, 8.0])
    x_next, states, acc = (np.array(v) for v in fm.rk4_stages(h)(x, tau))
    np.testing.assert_allclose(x_next.ravel(), np.array(fm.step(h)(x, tau)).ravel(), atol=1e-13)
    for j in range(4):
        assert np.abs(np.array(fm.residual(states[:6, j], states[6:, j], acc[:, j], tau))).max() < 1e-9
    k = [np.r_[states[6:, j], acc[:, j]] for j in range(4)]
    for j, c in enumerate((0.5, 0.5, 1.0)):
        np.testing.assert_allclose(states[:, j + 1], x + c * h * k[j], atol=1e-14)
    np.testing.assert_allclose(x_next.ravel(), x + h / 6 * (k[0] + 2 * k[1] + 2 * k[2] + k[3]), atol=1e-14)


def test_momentum_is_mujocos(plant):
    model, data, fm = plant
    from envs.dynamics import momentum

    q, qd, _ = next(_random_states(np.random.default_rng(2), 1))
    data.qpos[:], data.qvel[:] = q, qd
    mujoco.mj_forward(model, data)
    P, L, _ = momentum(model, data)
    np.testing.assert_allclose(np.array(fm.momentum(np.r_[q, qd])).ravel(), [*P, L], atol=1e-9)


@pytest.mark.parametrize("changes, match", [({"tube": -0.01}, "tube"), ({"torque_limit": math.nan}, "torque_limit"),
                                            ({"final": 0.0}, "final"), ({"n_intervals": 0}, "n_intervals"),
                                            ({"warm_starts": ("ppo",)}, "warm_starts")])
def test_bad_options_are_refused(changes, match):
    with pytest.raises(ValueError, match=match):
        LimitConfig(**changes)


@pytest.fixture(scope="module")
def reference():
    env = gym.make("envs:SpaceManipulator-v0", task="reference")
    env.reset()
    return env, env.unwrapped.replay_options()


def test_tube_limit_beats_the_cache_in_mujoco(reference):
    """A coarse (N = 20) 2 cm tube: MuJoCo's replay succeeds, costs less than the cache's optimum measured the
    same way, and its torque is the OCP's objective (τ replayed as solved); the states drift only by the
    coarse RK4 steps' error (0.5 s against MuJoCo's 5 ms ticks)."""
    env, options = reference
    result = solve_task(env, options, LimitConfig(tube=0.02, n_intervals=20, warm_starts=("optimal",)))
    assert result.solution.converged
    assert result.replay.success and result.replay.max_error < 0.021
    assert result.replay.episode_torque < result.warm_torques["optimal"]
    assert abs(result.drift) < 1e-9
    assert result.state_drift < 1e-3


def test_torque_limit_is_honoured(reference):
    env, options = reference
    limit = 30.0
    result = solve_task(env, options, LimitConfig(tube=0.045, torque_limit=limit, n_intervals=20,
                                                  warm_starts=("optimal",)))
    assert result.solution.converged
    assert np.abs(result.solution.torques).max() <= limit * (1 + 1e-6)
    assert result.replay.peak_torque <= limit * (1 + 1e-6)
    assert result.replay.success


def test_replay_refuses_a_bad_sequence(reference):
    env, options = reference
    with pytest.raises(ValueError, match="divide"):
        replay_torques(env, np.zeros((7, 3)), options)
    with pytest.raises(ValueError, match="finite"):
        replay_torques(env, np.full((10, 3), np.nan), options)


def test_exact_tracking_limit_never_exceeds_the_cache(reference):
    """Exact tracking with one torque per 0.2 s (N = 50): MuJoCo's replay costs no more than the cache's optimum,
    the best null-speed profile, measured the same way (MuJoCo's episode torque); the hand stays on the
    reference to the substeps' RK4 error."""
    env, options = reference
    result = solve_task(env, options, LimitConfig(tube=0.0, n_intervals=50, warm_starts=("optimal",)))
    assert result.solution.converged
    assert result.replay.success and result.replay.max_error < 1e-3
    assert result.replay.episode_torque <= result.warm_torques["optimal"]


@pytest.mark.parametrize("argv, match", [(["--tube", "-0.01"], "tube"), (["--torque-limit", "nan"], "torque_limit"),
                                         (["--task", "1000"], "evaluation"), (["--task", "x"], "--task")])
def test_command_line_refuses_bad_input(argv, match, capsys):
    from policies.limit.__main__ import main

    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert match in err and len(err.splitlines()) == 1
