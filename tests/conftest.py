"""Shared fixtures: a fresh env and helpers to place the robot at arbitrary states."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "osmesa")
for _name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_name, "1")  # as every command line of the project (envs.cli.single_threaded)

import tempfile

import gymnasium as gym
import hypothesis
import hypothesis.configuration
import mujoco
import numpy as np
import pytest

import envs  # noqa: F401  (registers SpaceManipulator-v0)
from envs.space_manipulator import SpaceManipulatorEnv


REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
hypothesis.settings.register_profile("project", database=None)  # no example database
hypothesis.settings.load_profile("project")


def pytest_sessionstart(session: pytest.Session) -> None:
    # Hypothesis's home (its constants cache, written while the test modules are collected) in pytest's
    # temp folder, not ``.hypothesis/`` in the working directory
    hypothesis.configuration.set_hypothesis_home_dir(session.config._tmp_path_factory.mktemp("hypothesis"))
    session.config.stash[_LEFT_BEHIND] = (set(os.listdir(REPO)), set(os.listdir(tempfile.gettempdir())))


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """Fail the run if it left a file in the clone's root or outside pytest's own folders in the
    system temp folder (run with TMPDIR set to a folder of its own where other jobs share /tmp)."""
    if _LEFT_BEHIND not in session.config.stash:
        return
    repo, temp = session.config.stash[_LEFT_BEHIND]
    new = sorted(set(os.listdir(REPO)) - repo) + sorted(
        os.path.join(tempfile.gettempdir(), name) for name in set(os.listdir(tempfile.gettempdir())) - temp
        if not name.startswith(("pytest-of-", "pymp-")))  # multiprocessing removes its pymp-* folders at exit
    if new:
        reporter = session.config.pluginmanager.get_plugin("terminalreporter")
        if reporter is not None:
            reporter.write_line(f"the tests left behind: {', '.join(new)}", red=True)
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


_LEFT_BEHIND = pytest.StashKey[tuple]()


@pytest.fixture(autouse=True, scope="session")
def _logs_in_pytest_temp(tmp_path_factory: pytest.TempPathFactory) -> None:
    """Nothing outside pytest's temp folder: MuJoCo's warning log (MUJOCO_LOG.TXT, else written to the
    working directory by the divergence tests), SB3's logger folders (else ``SB3-*`` in the system
    temp folder for a model that learns without a tensorboard folder), and torch's inductor cache."""
    config = mujoco.MjLogConfig.get()
    config.logfile = str(tmp_path_factory.mktemp("mujoco") / "MUJOCO_LOG.TXT")
    config.set()
    os.environ["SB3_LOGDIR"] = str(tmp_path_factory.mktemp("sb3"))
    os.environ["TORCHINDUCTOR_CACHE_DIR"] = str(tmp_path_factory.mktemp("torchinductor"))  # torch.load makes it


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
        from reference_dynamics import PlanarReference

        data.qvel[:] = PlanarReference(env.model).zero_momentum_velocity(data.qpos, qdot)  # zero momentum
        mujoco.mj_forward(env.model, data)
        env.invalidate_caches()


def random_bent_q(rng: np.random.Generator) -> np.ndarray:
    """Joint angles [3] away from the stretched singularity."""
    return np.array([rng.uniform(-1.5, 1.5), rng.choice([-1, 1]) * rng.uniform(0.4, 2.0),
                     rng.choice([-1, 1]) * rng.uniform(0.4, 2.0)])


def terms_match_reduction_at_a_random_state(env: SpaceManipulatorEnv, reference, rng: np.random.Generator):
    """Put the robot at a random bent state and base pose, and assert that the env's J*, H*, c*, F equal
    ``reference.reduction`` (``reference_dynamics.PlanarReference``, the tests' NumPy model); returns both."""
    set_state(env, random_bent_q(rng), rng.uniform(-1.0, 1.0, 3),
              base_pose=np.r_[rng.uniform(-1, 1, 2), rng.uniform(-np.pi, np.pi)])
    ours, theirs = env.terms(), reference.reduction(env.data.qpos, env.data.qvel[3:])
    np.testing.assert_allclose(ours.J_star, theirs.J_star, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ours.H_star, theirs.H_star, rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose(ours.c_star, theirs.c_star, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(ours.F, theirs.F, rtol=1e-12, atol=1e-14)
    return ours, theirs
