"""One episode of one policy, with an optional per-step trace: the loop every scorer shares.

    from evaluate.rollout import run_episode
    result = run_episode(make_policy("dme"), gym.make("SpaceManipulator-v0"))
    result.info["episode_torque"], result.row()["success"]

``run_episode`` resets the env (``seed``/``options`` as in ``env.reset``), binds the
policy with ``policy.reset(env)`` and steps until the episode ends. With ``record=True``
it also keeps an :class:`EpisodeTrace` (what the figures draw).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import gymnasium as gym
import mujoco
import numpy as np

import envs  # noqa: F401  (registers SpaceManipulator-v0)
from envs import dme
from envs.space_manipulator import SpaceManipulatorEnv
from policies import Policy, make_policy, unwrap
from policies.registry import check_spec

#: Final-info keys copied into a scoreboard row (units as in the env's info).
SUMMARY_KEYS = ("episode_torque", "episode_torque_l2", "success", "final_hand_error", "max_hand_error",
                "base_attitude_change", "mean_dme_deviation")
#: The torque limit's episode keys (``torque_limit``): the peak |τᵢ| per tick [N·m], the saturated ticks' fraction.
LIMIT_KEYS = ("episode_peak_torque", "saturated_fraction")


@dataclass
class EpisodeTrace:
    """Per-step record of one episode; index 0 is the state after reset, index k after step k.

    Attributes (n = steps + 1 samples):
        t: [n] time [s].
        qpos: [n, 6] MuJoCo positions (base_x [m], base_y [m], base_yaw [rad], q1..q3 [rad]).
        tau: [n, 3] joint torque applied at the end of each step [N·m] (0 at t = 0).
        torque: [n] accumulated ∫Σ|τᵢ|dt [N·m·s].
        dme_deviation: [n] angle between the DME major axis and the motion direction [rad]
            (NaN once diverged).
        hand: [n, 2] hand position [m], inertial frame.
        joints: [n, 4, 2] positions of joints 1–3 and the hand [m] (the arm's stick figure).
        base_corners: [n, 4, 2] corners of the base's rectangle (its MJCF box geom ``base_geom``;
            without one, a segment of length 2 × mount offset) [m].
        G: [n, 2, 2] DME matrix (eq. 7) [1/(m/s²)² per (N·m)²]; NaN once diverged.
        reference: [n, 2] minimum-jerk reference hand position [m].
        frames: rendered RGB frames [H, W, 3] uint8 (only with ``render_every``).
    """

    t: np.ndarray
    qpos: np.ndarray
    tau: np.ndarray
    torque: np.ndarray
    dme_deviation: np.ndarray
    hand: np.ndarray
    joints: np.ndarray
    base_corners: np.ndarray
    G: np.ndarray
    reference: np.ndarray
    frames: list[np.ndarray] = field(default_factory=list)

    @property
    def q(self) -> np.ndarray:
        """[n, 3] joint angles [rad]."""
        return self.qpos[:, 3:]


@dataclass
class EpisodeResult:
    """Outcome of :func:`run_episode`.

    Attributes:
        info: the env's info dict of the last step (holds the episode summary keys).
        steps: agent steps taken.
        seed: the seed passed to ``env.reset`` (None: not reseeded).
        task: the env's task name ("reference" or "random").
        q0: [3] initial joint angles [rad]; start, target: [2] hand positions [m].
        clipped_actions: actions the policy had to clip to [−1, 1] in this episode.
        q_final: [3] joint angles at the end [rad] (shows a reconfigured arm, e.g. a flipped elbow).
        trace: per-step record when ``record=True``.
    """

    info: dict[str, Any]
    steps: int
    seed: int | None
    task: str
    q0: np.ndarray
    start: np.ndarray
    target: np.ndarray
    clipped_actions: int
    q_final: np.ndarray | None = None
    trace: EpisodeTrace | None = None

    def row(self, extra: Sequence[str] = ()) -> dict[str, Any]:
        """Flat, JSON-ready summary (floats, bools, ints; NaN as None), with the info's ``extra`` keys
        (e.g. :data:`LIMIT_KEYS`) after :data:`SUMMARY_KEYS`."""
        out: dict[str, Any] = {"task": self.task, "seed": self.seed, "steps": self.steps,
                               "diverged": bool(self.info.get("diverged", False))}
        for key in (*SUMMARY_KEYS, *extra):
            value = self.info.get(key, float("nan"))
            out[key] = bool(value) if key == "success" else _finite_or_none(value)
        dev = out["mean_dme_deviation"]
        out["mean_dme_deviation_deg"] = None if dev is None else math.degrees(dev)
        att = out["base_attitude_change"]
        out["base_attitude_change_deg"] = None if att is None else math.degrees(att)
        out["clipped_actions"] = self.clipped_actions
        out.update({f"q0_{i + 1}": float(v) for i, v in enumerate(self.q0)})
        if self.q_final is not None:
            out.update({f"q_end_{i + 1}": _finite_or_none(v) for i, v in enumerate(self.q_final)})
        out.update(start_x=float(self.start[0]), start_y=float(self.start[1]),
                   target_x=float(self.target[0]), target_y=float(self.target[1]))
        return out


def _finite_or_none(value: Any) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


class _Recorder:
    """Collects an :class:`EpisodeTrace` from the unwrapped env after reset and each step."""

    def __init__(self, env: SpaceManipulatorEnv, render_env: gym.Env | None, render_every: int) -> None:
        self.env = env
        self.render_env = render_env
        self.render_every = render_every
        model = env.model
        self.joint_ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"q{i}") for i in (1, 2, 3)]
        geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "base_geom")
        if geom >= 0 and model.geom_type[geom] == mujoco.mjtGeom.mjGEOM_BOX:
            self.frame = ("geom", geom)
            half = model.geom_size[geom, :2]
        else:  # an alternative MJCF without the box: a segment of the mount-offset length
            self.frame = ("body", mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "base"))
            half = np.array([env.params.mount_offset, 0.0])
        # Corners in the frame, counter-clockwise.
        self.corners_local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float) * half
        self.rows: dict[str, list[Any]] = {k: [] for k in ("t", "qpos", "tau", "torque", "dev", "hand", "joints",
                                                           "base", "G", "ref")}
        self.frames: list[np.ndarray] = []
        self.cum_torque = 0.0

    def sample(self, info: dict[str, Any] | None) -> None:
        env, data, r = self.env, self.env.data, self.rows
        diverged = bool(info and info.get("diverged"))
        if info is None:
            tau = np.zeros(3)
            # The env computes the deviation only inside its observation; recompute at t = 0.
            dev = dme.axis_deviation(env.axis_sensitivity().axis.alpha, env.task.direction)
        else:
            tau = np.asarray(info["tau"], dtype=float)
            self.cum_torque += float(info["torque_integral"])
            dev = float(info["dme_deviation"])
        G = np.full((2, 2), np.nan) if diverged else env.axis_sensitivity().G.copy()
        kind, idx = self.frame
        pos, mat = (data.geom_xpos, data.geom_xmat) if kind == "geom" else (data.xpos, data.xmat)
        base = pos[idx, :2] + self.corners_local @ mat[idx].reshape(3, 3)[:2, :2].T
        joints = np.vstack([data.xanchor[self.joint_ids, :2], env.hand_position()[None]])
        r["t"].append(env.t)
        r["qpos"].append(data.qpos.copy())
        r["tau"].append(tau)
        r["torque"].append(self.cum_torque)
        r["dev"].append(dev)
        r["hand"].append(env.hand_position())
        r["joints"].append(joints)
        r["base"].append(base)
        r["G"].append(G)
        r["ref"].append(env.profile(env.t)[0])
        step = env.step_count
        if self.render_env is not None and (step % self.render_every == 0 or env.done):
            self.frames.append(np.asarray(self.render_env.render()).copy())

    def trace(self) -> EpisodeTrace:
        r = self.rows
        return EpisodeTrace(t=np.asarray(r["t"]), qpos=np.asarray(r["qpos"]), tau=np.asarray(r["tau"]),
                            torque=np.asarray(r["torque"]), dme_deviation=np.asarray(r["dev"]),
                            hand=np.asarray(r["hand"]), joints=np.asarray(r["joints"]),
                            base_corners=np.asarray(r["base"]), G=np.asarray(r["G"]), reference=np.asarray(r["ref"]),
                            frames=self.frames)


def run_episode(policy: Policy, env: gym.Env, seed: int | None = None, options: dict[str, Any] | None = None,
                record: bool = False, render_every: int = 0) -> EpisodeResult:
    """Run one episode of ``policy`` on ``env`` (a ``SpaceManipulator-v0``, wrapped or not).

    Args:
        policy: any :class:`policies.Policy` (``reset(env)`` then ``predict(obs)``).
        env: the environment; it is reset here.
        seed: passed to ``env.reset``; with ``task="random"`` seed s is task s.
        options: passed to ``env.reset`` (``q0``, ``target``/``displacement``).
        record: keep an :class:`EpisodeTrace` in ``result.trace``.
        render_every: with ``record`` and an ``rgb_array`` env, render every k-th agent step
            (and the first and last) into ``result.trace.frames``.

    Returns:
        :class:`EpisodeResult` whose ``info`` is the final step's info dict.
    """
    obs, _ = env.reset(seed=seed, options=options)
    base = unwrap(env)
    policy.reset(env)
    clipped_before = policy.clip_count
    recorder = None
    if record:
        render_env = env if (render_every > 0 and base.render_mode == "rgb_array") else None
        recorder = _Recorder(base, render_env, render_every)
        recorder.sample(None)
    steps = 0
    while True:
        action, _ = policy.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        if recorder is not None:
            recorder.sample(info)
        if terminated or truncated:
            break
    return EpisodeResult(info=info, steps=steps, seed=seed, task=base.settings.task, q0=base.task.q0.copy(),
                         start=base.task.start.copy(), target=base.task.target.copy(),
                         clipped_actions=policy.clip_count - clipped_before, q_final=base.data.qpos[3:].copy(),
                         trace=None if recorder is None else recorder.trace())


# ---------------------------------------------------------------------- policy specs
class PolicySpecError(ValueError):
    """A policy spec that names no known policy or a model that cannot be loaded."""


def load_policy(spec: str, **kwargs: Any) -> Policy:
    """``policies.make_policy(spec, **kwargs)`` with every failure as a one-line :class:`PolicySpecError`."""
    try:
        check_spec(spec)
    except ValueError as err:
        raise PolicySpecError(str(err)) from None
    try:
        return make_policy(spec, **kwargs)
    except (FileNotFoundError, ValueError) as err:  # ModelLoadError is a ValueError
        raise PolicySpecError(f"policy {spec!r}: {err}") from None


def make_env(task: str = "reference", policy: Policy | None = None, **kwargs: Any) -> gym.Env:
    """``gym.make("SpaceManipulator-v0", task=task, **kwargs)``, in the settings ``policy`` acts in (its
    ``env_kwargs``: the limit's torque mode, mpc-path's path mode) where one is given; ``kwargs`` win over them
    (a board's variant: ``action_mode="path_along"`` for mpc-path)."""
    return gym.make(envs.ENV_ID, task=task, **{**getattr(policy, "env_kwargs", {}), **kwargs})
