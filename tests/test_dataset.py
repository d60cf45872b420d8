"""train.dataset: the training set's optima replayed in the twin as (observation, action) pairs that
match the MuJoCo env's replay of the same profiles."""

from __future__ import annotations

import os

import gymnasium as gym
import numpy as np
import pytest

from policies import profile_set
from policies.optimal import NullProfilePolicy, agent_step_basis
from tests.test_twin_vector import OBS_TOLERANCES
from train.dataset import Trajectories, main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TRAINING_SET = os.path.join(ROOT, "train", "data", "optimal_profiles")
TASKS = 3  # the set's first tasks (seeds 10000-10002), 10 s episodes in the twin


@pytest.fixture(scope="module")
def replayed(tmp_path_factory) -> tuple[profile_set.ProfileSet, Trajectories]:
    """``python -m train.dataset --tasks 3``: the set's first tasks and their replay."""
    out = tmp_path_factory.mktemp("dataset") / "trajectories.npz"
    assert main(["--dataset", TRAINING_SET, "--out", str(out), "--tasks", str(TASKS)]) == 0
    return profile_set.load(TRAINING_SET).select(slice(0, TASKS)), Trajectories.load(str(out))


def test_replay_gives_the_stored_mujoco_torque_and_the_profiles_null_speed(replayed):
    profiles, traj = replayed
    np.testing.assert_array_equal(traj.seed, profiles.seed)
    assert traj.observations.shape == (TASKS, 100, 31) and traj.observations.dtype == np.float32
    assert traj.actions.shape == (TASKS, 100) and traj.actions.dtype == np.float32
    assert traj.success.all() and profiles.success.all()
    # the exact twin's torque of the stored profile: the MuJoCo replay's within 3e-3 (seen ≤ 4.5e-4),
    # and the twin torque the solver stored, to rounding
    np.testing.assert_allclose(traj.twin_torque, profiles.episode_torque, rtol=3e-3)
    np.testing.assert_allclose(traj.twin_torque, profiles.twin_torque, rtol=1e-9)
    np.testing.assert_array_equal(traj.pinv_torque, profiles.pinv_torque)
    # the action at step k is the null_speed agent action s(t_{k+1}) / ν_max (ν_max = 1 rad/s)
    speeds = profiles.coefficients @ agent_step_basis(profiles.coefficients.shape[1], gym.make(
        "SpaceManipulator-v0", task="random").unwrapped.settings).T
    np.testing.assert_array_equal(traj.actions, speeds.astype(np.float32))


def test_replayed_observations_are_the_mujoco_envs(replayed):
    """The MuJoCo env replaying the same profile (as ``optimal`` does) observes what the twin recorded,
    step by step, within the twin's tracking-lag tolerances of tests/test_twin_vector.py."""
    profiles, traj = replayed
    env = gym.make("SpaceManipulator-v0", task="random")
    basis = agent_step_basis(profiles.coefficients.shape[1], env.unwrapped.settings)
    worst = np.zeros(31)
    for i, seed in enumerate(profiles.seed):
        policy = NullProfilePolicy(basis @ profiles.coefficients[i])
        obs, _ = env.reset(seed=int(seed))
        policy.reset(env)
        for k in range(traj.actions.shape[1]):
            worst = np.maximum(worst, np.abs(traj.observations[i, k] - obs))
            action, _ = policy.predict(obs)
            # the env action is the recorded agent action along n
            np.testing.assert_allclose(action, traj.actions[i, k] * env.unwrapped.null_vector(), atol=1e-7)
            obs, _, terminated, truncated, info = env.step(action)
        assert truncated and not terminated
        assert info["episode_torque"] == pytest.approx(profiles.episode_torque[i], rel=1e-12)  # the stored replay
    for group, tolerance, why in OBS_TOLERANCES:
        if group == slice(28, 31):  # the previous action s·n(q) is a function of q here, as n is (seen 1.6e-6)
            tolerance, why = 1e-4, "previous action s·n(q): n's tolerance"
        assert worst[group].max() <= tolerance, (why, worst[group])


@pytest.mark.parametrize("argv, message", [
    (["--out", "{tmp}/t.npz", "--tasks", "-1"], "--tasks must be ≥ 0"),
    (["--out", "{tmp}/t.npz", "--tasks", "x"], "argument --tasks: invalid int value"),
    (["--tasks", "1"], "the following arguments are required: --out"),
    (["--out", "{tmp}/missing/t.npz"], "--out must be a .npz file in an existing folder"),
    (["--out", "{tmp}/t.txt"], "--out must be a .npz file in an existing folder"),
    (["--out", "{tmp}/t.npz", "--dataset", "{tmp}"], "no solved tasks (seeds_*.npz) in"),
    (["--out", "{tmp}/t.npz", "--dataset", "{tmp}/bad"], "is not a profile-set part (missing"),
])
def test_bad_input_exits_2_with_one_line(argv, message, tmp_path, capsys):
    (tmp_path / "bad").mkdir()
    np.savez(tmp_path / "bad" / "seeds_1-2.npz", seed=np.array([1, 2]))
    assert main([a.format(tmp=tmp_path) for a in argv]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and err.startswith("python -m train.dataset: error: ") and message in err, err
    assert not (tmp_path / "t.npz").exists() and not (tmp_path / "t.txt").exists()
