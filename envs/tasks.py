"""Hand-motion tasks: the paper's reference task, a seeded random distribution, and the
straight-line minimum-jerk profile the hand follows.

A task is the initial joint configuration and a target fixed in the inertial frame; the
base starts at rest at the origin with attitude 0. Positions are [m], inertial frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from envs import rules

#: Paper §4 reference task: q(0) and the hand's displacement over the motion.
REFERENCE_Q0_DEG = (15.0, -45.0, -20.0)
REFERENCE_DISPLACEMENT = (-1.2, 0.7)

#: Random-task distribution (radians and metres); see :func:`sample_random_task`.
RANDOM_Q1_RANGE = np.deg2rad((-75.0, 75.0))
RANDOM_BEND_RANGE = np.deg2rad((25.0, 110.0))
RANDOM_DISTANCE_RANGE = (0.5, 2.0)
REACH_CHECK_POINTS = 41


@dataclass(frozen=True)
class Task:
    """One hand-motion task.

    Attributes:
        q0: [3] initial joint angles [rad].
        start: [2] initial hand position [m], inertial frame.
        target: [2] target hand position [m], inertial frame.
    """

    q0: np.ndarray
    start: np.ndarray
    target: np.ndarray

    @property
    def displacement(self) -> np.ndarray:
        """target − start [2, m]."""
        return self.target - self.start

    @property
    def direction(self) -> np.ndarray:
        """Unit vector [2] of the straight line, the direction of hand motion."""
        return self.displacement / np.linalg.norm(self.displacement)


class MinimumJerkProfile:
    """Quintic (minimum-jerk) straight-line reference from ``start`` to ``target`` in ``T`` s.

    p_ref(t) = start + (target − start)·s(t), with s of ``envs.rules.min_jerk``, held at the
    target for t ≥ T.
    """

    def __init__(self, start: np.ndarray, target: np.ndarray, duration: float) -> None:
        self.start = np.asarray(start, dtype=float)
        self.delta = np.asarray(target, dtype=float) - self.start
        self.duration = float(duration)
        self._start_xy = tuple(self.start.tolist())
        self._delta_xy = tuple(self.delta.tolist())

    def at(self, t: float) -> tuple[float, float, float, float]:
        """(x, y) [m] and (ẋ, ẏ) [m/s] of the reference at time t [s], as floats (the control tick's form)."""
        s, ds = rules.min_jerk(float(t), self.duration)
        (x0, y0), (dx, dy) = self._start_xy, self._delta_xy
        return x0 + dx * s, y0 + dy * s, dx * ds, dy * ds

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Reference position [2, m] and velocity [2, m/s] at time t [s]."""
        x, y, vx, vy = self.at(t)
        return np.array([x, y]), np.array([vx, vy])


def planar_forward_kinematics(q: np.ndarray, mount: np.ndarray, link_lengths: np.ndarray) -> np.ndarray:
    """Hand position [2] of the arm with the base at the origin and attitude 0.

    Used only to pre-check tasks before the simulation exists; the simulation's own
    kinematics are MuJoCo's.
    """
    angles = np.cumsum(q)
    return mount + np.array([np.sum(link_lengths * np.cos(angles)), np.sum(link_lengths * np.sin(angles))])


def line_is_reachable(shoulder: np.ndarray, start: np.ndarray, target: np.ndarray, reach: float, margin: float) -> bool:
    """Whether every point of the segment start→target lies in the annulus
    ``margin ≤ ‖p − shoulder‖ ≤ reach − margin`` around joint 1.

    The margin keeps the arm away from the stretched (and folded) singularity and
    leaves room for the base to drift while the arm moves.
    """
    s = np.linspace(0.0, 1.0, REACH_CHECK_POINTS)[:, None]
    dist = np.linalg.norm(start + s * (target - start) - shoulder, axis=1)
    return bool(np.all(dist >= margin) and np.all(dist <= reach - margin))


def reference_task(mount: np.ndarray, link_lengths: np.ndarray) -> Task:
    """The paper's task: q(0) = (15°, −45°, −20°), hand moving by (−1.2, +0.7) m."""
    q0 = np.deg2rad(np.array(REFERENCE_Q0_DEG))
    start = planar_forward_kinematics(q0, mount, link_lengths)
    return Task(q0=q0, start=start, target=start + np.array(REFERENCE_DISPLACEMENT))


def sample_random_task(rng: np.random.Generator, mount: np.ndarray, link_lengths: np.ndarray,
                       margin: float, max_tries: int = 10_000) -> Task:
    """Draw a task: a bent arm and a reachable straight line of 0.5–2.0 m.

    q1 ~ U(−75°, 75°); q2, q3 ~ ±U(25°, 110°) with random signs (bent, away from the
    stretched singularity); direction ~ U(0, 2π); distance ~ U(0.5, 2.0) m. Draws whose
    line leaves the reachable annulus (:func:`line_is_reachable`) are rejected.
    """
    reach = float(np.sum(link_lengths))
    for _ in range(max_tries):
        q0 = np.array([
            rng.uniform(*RANDOM_Q1_RANGE),
            rng.choice([-1.0, 1.0]) * rng.uniform(*RANDOM_BEND_RANGE),
            rng.choice([-1.0, 1.0]) * rng.uniform(*RANDOM_BEND_RANGE),
        ])
        start = planar_forward_kinematics(q0, mount, link_lengths)
        heading = rng.uniform(0.0, 2.0 * np.pi)
        distance = rng.uniform(*RANDOM_DISTANCE_RANGE)
        target = start + distance * np.array([np.cos(heading), np.sin(heading)])
        if line_is_reachable(mount, start, target, reach, margin):
            return Task(q0=q0, start=start, target=target)
    raise RuntimeError("no reachable random task found; the reach margin is too large for this arm")


def draw_task(task: str, rng: np.random.Generator | None, mount: np.ndarray, link_lengths: np.ndarray,
              margin: float) -> Task:
    """The env's task draw, for every backend: the paper's task (``task="reference"``), or a random
    one from ``rng`` (:func:`sample_random_task`) with reach margin ``margin`` [m]."""
    if task == "reference":
        return reference_task(mount, link_lengths)
    if rng is None:
        raise ValueError("a random task needs a generator")
    return sample_random_task(rng, mount, link_lengths, margin)


def seeded_task(seed: int | None, mount: np.ndarray, link_lengths: np.ndarray, margin: float) -> Task:
    """The task of ``reset(seed=seed)`` on ``task="random"`` (None: the reference task)."""
    from gymnasium.utils import seeding

    if seed is None:
        return draw_task("reference", None, mount, link_lengths, margin)
    rng, _ = seeding.np_random(int(seed))
    return draw_task("random", rng, mount, link_lengths, margin)
