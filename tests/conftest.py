"""Shared fixtures: a fresh env and helpers to place the robot at arbitrary states."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "osmesa")
for _name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_name, "1")  # as every command line of the project (envs.cli.single_threaded)

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import envs  # noqa: F401  (registers SpaceManipulator-v0)
from envs.space_manipulator import SpaceManipulatorEnv


@pytest.fixture
def env() -> SpaceManipulatorEnv:
    e = gym.make("SpaceManipulator-v0").unwrapped
    e.reset(seed=0)
    yield e
    e.close()


def set_state(env: SpaceManipulatorEnv, q: np.ndarray, qdot: np.ndarray | None = None,
              base_pose: np.ndarray | None = None) -> None:
    """Put the robot at joint angles q [3] (and joint rates qdot [3]) with zero momentum."""
    data = env.data
    data.qpos[:3] = np.zeros(3) if base_pose is None else base_pose
    data.qpos[3:] = q
    data.qvel[:] = 0.0
    mujoco.mj_forward(env.model, data)
    env.invalidate_caches()
    if qdot is not None:
        from reference_dynamics import MujocoReduction

        X = MujocoReduction(env.model).compute(data).X  # MuJoCo's own H_b⁻¹ H_bm
        data.qvel[3:] = qdot
        data.qvel[:3] = -X @ qdot  # zero linear and angular momentum
        mujoco.mj_forward(env.model, data)
        env.invalidate_caches()


def random_bent_q(rng: np.random.Generator) -> np.ndarray:
    """Joint angles [3] away from the stretched singularity."""
    return np.array([rng.uniform(-1.5, 1.5), rng.choice([-1, 1]) * rng.uniform(0.4, 2.0),
                     rng.choice([-1, 1]) * rng.uniform(0.4, 2.0)])
