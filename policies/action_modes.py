"""What a trained agent's action means: the one owner of the action modes.

A ``SpaceManipulator-v0`` action is ν/ν_max [3], the null-space joint-velocity request
that the env projects into the null space of J* (the null-space term of eq. 22). An agent
acts through one *mode*, optionally as a *residual* on an analytic expert:

============  ========================  ==========================================  ==============
mode          agent action a            null-speed state s [env-action units]       env action
============  ========================  ==========================================  ==============
joint         [3]                       unused                                      clip(a)
null_speed    [1]                       s = clip(a)                                 s·n
null_accel    [1]                       s ← clip(s + step·clip(a), ±1)              s·n
null_knots    [1], a knot κ once per    s ← s + (clip(κ) − s) / (hold − p),         s·n
              ``hold`` env steps        p = 0 … hold − 1 (a linear ramp to κ)
null_spline   [K], once per episode:    s = B[p] · clip(c), p = 0 … spline_steps − 1  s·n
              K B-spline coefficients   (B: the optimum's clamped cubic basis)
path          [3]: s, path action       s = clip(a₀)                                [s·n, clip(a₁, a₂)]
              along and across
path_along    [2]: s, path action       s = clip(a₀)                                [s·n, clip(a₁)]
              along
============  ========================  ==========================================  ==============

"path" and "path_along" act in the env's ``path`` action modes of the same names (``envs.kernel.path``: the
path action is the rate of the hand reference's bounded correction, along and across the line); the agent
sees the env's 35 observations there (the 31 and the correction's four).

"null_spline" is the off-line optimum's family (``policies.optimal.basis``): the agent chooses the
episode's whole null-speed profile, K = ``spline_coef`` coefficients in env-action units, from its
first observation, and the profile is replayed along n(q) like the optimum's (a contextual bandit:
exploration perturbs a smooth profile instead of every step's speed).

n is the unit null vector of J* [3] (``env.unwrapped.null_vector()``). With ``residual``
the env action is clip(expert + residual_scale · (the mode's env action), ±1). In the modes
that integrate s ("null_accel", "null_knots") s starts at 0 on reset and is appended to
the observation, since the agent cannot see it otherwise.

The maps are pure functions of arrays (:func:`integrate_null_speed`, :func:`ramp_to_knot`,
:func:`augment_observation`, … and the :class:`ActionSpec` methods ``step``, ``observe`` and
``imitation_target``) that take NumPy arrays or torch tensors with any leading batch
dimensions, so a batched torch twin of the env can apply exactly these semantics. The
training wrapper (``train.wrappers.ActionModeWrapper``) and the model loader
(``policies.LearnedPolicy``) are thin users: both drive an :class:`ActionDecoder`.

:class:`ActionSpec` is the serialized form, stored in a model folder's ``policy.json``
with a ``schema_version``.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Union

import numpy as np

from envs.settings import PATH_AXES

if TYPE_CHECKING:
    import gymnasium as gym
    import torch

    from policies.base import Policy

Array = Union[np.ndarray, "torch.Tensor"]

MODES = ("joint", "null_speed", "null_accel", "null_knots", "null_spline", "path", "path_along")
#: The agent's path modes and their path components: the env's ``path`` action modes of the same names.
PATH_MODES = PATH_AXES
#: Modes whose null-speed state s is integrated over steps and shown to the agent.
STATEFUL_MODES = ("null_accel", "null_knots")
#: ``policy.json`` layout written by this version; files without ``schema_version`` are version 1.
#: Bump it when a key is removed or changes meaning. A key added with a default that keeps the
#: older files' behaviour (``drop_observations``, ``task_features``) keeps the version: older
#: files load unchanged, and older readers refuse the unknown key by name.
SCHEMA_VERSION = 1
#: ``policy.json`` keys besides the action's own that the trainer records (ignored on load).
INFO_KEYS = ("env_kwargs", "task", "algo")


def _is_torch(x: Any) -> bool:
    return type(x).__module__.startswith("torch")


def clip_unit(x: Array) -> Array:
    """x clipped to [−1, 1], elementwise (NumPy array or torch tensor)."""
    return x.clamp(-1.0, 1.0) if _is_torch(x) else np.clip(x, -1.0, 1.0)


def null_speed_action(speed: Array, null_vector: Array) -> Array:
    """Env action s·n [..., 3] for null speeds s [...] and unit null vectors n [..., 3]."""
    return speed[..., None] * null_vector


def integrate_null_speed(speed: Array, rate: Array, step: float) -> Array:
    """"null_accel": s ← clip(s + step·clip(rate), ±1); speed, rate [...] → [...]."""
    return clip_unit(speed + step * clip_unit(rate))


def ramp_to_knot(speed: Array, knot: Array, phase: int | Array, hold: int) -> Array:
    """"null_knots": the next null speed of a linear ramp that reaches ``knot`` after ``hold`` env steps.

    At env step p = ``phase`` (0 … hold − 1) of a segment, s ← s + (κ − s) / (hold − p).
    From s₀ this gives s₀ + (κ − s₀)·(p + 1)/hold, and exactly κ at the segment's last step.
    """
    return speed + (knot - speed) / (hold - phase)


@functools.lru_cache(maxsize=8)
def spline_rows(n_coef: int, steps: int) -> np.ndarray:
    """"null_spline": the basis [steps × n_coef] of the optimum's clamped cubic B-spline over an episode
    of ``steps`` agent steps, sampled at the end of each step (``policies.optimal.basis``)."""
    from policies.optimal.basis import spline_basis

    return spline_basis(n_coef, 0.0, float(steps), np.arange(1, steps + 1, dtype=float))


def spline_speed(coefficients: Array, phase: int, n_coef: int, steps: int) -> Array:
    """"null_spline": the null speed B[phase] · clip(c) [...] of coefficients c [..., n_coef]."""
    row = spline_rows(n_coef, steps)[phase].copy()  # the cached basis stays as it is
    if _is_torch(coefficients):
        import torch

        row = torch.as_tensor(row, dtype=coefficients.dtype, device=coefficients.device)
    return (clip_unit(coefficients) * row).sum(-1)


def concatenate(first: Array, second: Array) -> Array:
    """[..., m] and [..., k] → [..., m + k] (NumPy arrays or torch tensors)."""
    if _is_torch(first):
        import torch

        return torch.cat([first, second], dim=-1)
    return np.concatenate([first, second], axis=-1)


def residual_action(expert_action: Array, action: Array, scale: float) -> Array:
    """clip(expert + scale · clip(action), ±1) [..., 3]: the residual on an expert's env action."""
    return clip_unit(expert_action + scale * clip_unit(action))


#: Size of :func:`task_features`.
TASK_FEATURES = 8


def task_features(q_start: Array, displacement: Array) -> Array:
    """The task as the agent sees it with ``task_features``: cos and sin of the start joint
    angles q(0) [..., 3] and the hand's displacement target − start [..., 2, m] / 2 m → [..., 8]."""
    from envs.rules import DISPLACEMENT_SCALE

    if _is_torch(q_start):
        import torch

        return torch.cat([torch.cos(q_start), torch.sin(q_start), displacement / DISPLACEMENT_SCALE], dim=-1)
    q_start = np.asarray(q_start, dtype=np.float64)
    return np.concatenate([np.cos(q_start), np.sin(q_start), np.asarray(displacement, dtype=np.float64) / DISPLACEMENT_SCALE],
                          axis=-1)


def augment_observation(observation: Array, speed: Array) -> Array:
    """The agent's observation in a stateful mode: the env's [..., 31] plus s, [..., 32].

    NumPy input gives float32 (the observation space's dtype); a tensor keeps its dtype.
    """
    if _is_torch(observation):
        import torch

        return torch.cat([observation, speed[..., None].to(observation.dtype)], dim=-1)
    speed = np.asarray(speed, dtype=np.float32)
    return np.concatenate([np.asarray(observation, dtype=np.float32), speed[..., None]], axis=-1)


@dataclass(frozen=True)
class ActionSpec:
    """How an agent action becomes an env action (one mode, optionally residual).

    The defaults here are the only ones: ``train.config.RunConfig`` and the loader take
    theirs from this class.

    Args:
        action_mode: one of :data:`MODES`.
        residual: add the agent's (mode) action, × ``residual_scale``, to the expert's.
        residual_scale: residual authority, in env-action units.
        expert: the residual's expert, a :func:`policies.make_policy` spec.
        expert_kwargs: its constructor arguments.
        null_accel_step: "null_accel": largest change of s per agent step [env-action units].
        knot_hold: "null_knots": env steps per knot (≥ 1).
        drop_observations: env observation indices the agent does not see (zeroed), e.g.
            the hand error (12, 13), which the twin's ideal tracking leaves at a tenth of MuJoCo's
            (0–30, and the ``path`` modes' 31–34).
        task_features: append the task (:func:`task_features`) to the agent's observation.
        spline_coef: "null_spline": the profile's B-spline coefficients (the agent's action size, ≥ 4).
        spline_steps: "null_spline": agent steps of the profile, the episode's (the env checks it).
    """

    action_mode: str = "joint"
    residual: bool = False
    residual_scale: float = 0.5
    expert: str = "dme"
    expert_kwargs: dict[str, Any] = field(default_factory=dict)
    null_accel_step: float = 0.03
    knot_hold: int = 10
    drop_observations: tuple[int, ...] = ()
    task_features: bool = False
    spline_coef: int = 12
    spline_steps: int = 100

    def __post_init__(self) -> None:
        if self.action_mode not in MODES:
            raise ValueError(f"action_mode must be one of {', '.join(MODES)}; got {self.action_mode!r}")
        for name in ("residual_scale", "null_accel_step"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        for name, least, what in (("knot_hold", 1, "a positive integer number of env steps"),
                                  ("spline_coef", 4, "an integer of at least 4 (a cubic B-spline)"),
                                  ("spline_steps", 1, "a positive integer number of agent steps")):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < least:
                raise ValueError(f"{name} must be {what}, got {value!r}")
        if self.residual and self.action_mode in PATH_MODES:
            raise ValueError(f"{self.action_mode}: a residual adds the expert's null-space action [3] to the mode's; "
                             "the path modes have none")
        drop = tuple(self.drop_observations)
        integers = all(isinstance(i, int) and not isinstance(i, bool) for i in drop)
        # the card mode's 31 without the kernel's import (a refusal costs no numba); a path mode's 35 past them
        size = self.env_observation_size if integers and any(i >= 31 for i in drop) else 31
        if any(isinstance(i, bool) or not isinstance(i, int) or not 0 <= i < size for i in drop):
            raise ValueError(f"drop_observations must be env observation indices 0–{size - 1}, got {list(drop)!r}")
        object.__setattr__(self, "drop_observations", tuple(sorted(set(drop))))

    # ------------------------------------------------------------------ shapes
    @property
    def agent_dim(self) -> int:
        """Size of the agent's action: 3 (joint), ``spline_coef`` ("null_spline") or 1 (the other null modes)."""
        return {"joint": 3, "null_spline": self.spline_coef}.get(self.action_mode, 1 + self.path_axes)

    @property
    def path_axes(self) -> int:
        """The path action's components (the ``path`` modes; 0 in the others)."""
        return PATH_MODES.get(self.action_mode, 0)

    @property
    def hold(self) -> int:
        """Env steps per agent action (``knot_hold`` for "null_knots", ``spline_steps`` for "null_spline", else 1)."""
        return {"null_knots": self.knot_hold, "null_spline": self.spline_steps}.get(self.action_mode, 1)

    def check_episode(self, n_steps: int) -> None:
        """ValueError unless an episode of ``n_steps`` agent steps fits the mode ("null_spline": its profile's)."""
        if self.action_mode == "null_spline" and n_steps != self.spline_steps:
            raise ValueError(f"null_spline: the profile spans spline_steps = {self.spline_steps} agent steps, but the "
                             f"env's episode has {n_steps} (set action.spline_steps: {n_steps})")

    @property
    def observes_speed(self) -> bool:
        """Whether s is appended to the agent's observation (stateful modes)."""
        return self.action_mode in STATEFUL_MODES

    # ------------------------------------------------------------------ maps
    def step(self, agent_action: Array, speed: Array, null_vector: Array, phase: int | Array = 0,
             expert_action: Array | None = None) -> tuple[Array, Array]:
        """One env step: (env action [..., 3], new null speed [...]).

        Args:
            agent_action: [..., agent_dim], held for :attr:`hold` env steps.
            speed: the null-speed state s [...] (any value in "joint" mode).
            null_vector: unit null vector n of J* at the current state [..., 3].
            phase: env step within the agent action, 0 … hold − 1 ("null_knots" only).
            expert_action: the expert's env action [..., 3] at this state (residual only).
        """
        action, new_speed = self.mode_step(agent_action, speed, null_vector, phase)
        return self.apply_residual(action, expert_action), new_speed

    def mode_step(self, agent_action: Array, speed: Array, null_vector: Array,
                  phase: int | Array = 0) -> tuple[Array, Array]:
        """:meth:`step` without the residual: (the mode's env action [..., 3], new null speed [...])."""
        mode = self.action_mode
        if mode == "joint":
            return clip_unit(agent_action), speed
        if mode in PATH_MODES:
            new_speed = clip_unit(agent_action[..., 0])
            return concatenate(null_speed_action(new_speed, null_vector), clip_unit(agent_action[..., 1:])), new_speed
        if mode == "null_spline":
            new_speed = spline_speed(agent_action, int(phase), self.spline_coef, self.spline_steps)
            return null_speed_action(new_speed, null_vector), new_speed
        a = agent_action[..., 0]
        if mode == "null_speed":
            new_speed = clip_unit(a)
        elif mode == "null_accel":
            new_speed = integrate_null_speed(speed, a, self.null_accel_step)
        else:
            new_speed = ramp_to_knot(speed, clip_unit(a), phase, self.knot_hold)
        return null_speed_action(new_speed, null_vector), new_speed

    def apply_residual(self, action: Array, expert_action: Array | None) -> Array:
        """The final env action [..., 3]: the mode's ``action`` itself, or the residual on ``expert_action``."""
        if not self.residual:
            return action
        if expert_action is None:
            raise ValueError("a residual action needs the expert's action")
        return residual_action(expert_action, action, self.residual_scale)

    def observe(self, observation: Array, speed: Array, task: Array | None = None) -> Array:
        """The agent's observation [..., :meth:`observation_size`]: the env's [..., 31] with
        :attr:`drop_observations` zeroed, then s in stateful modes, then ``task`` [..., 8]
        (:func:`task_features`) with ``task_features``."""
        if self.drop_observations:
            observation = observation.clone() if _is_torch(observation) else np.array(observation, copy=True)
            observation[..., list(self.drop_observations)] = 0.0
        if self.observes_speed:
            observation = augment_observation(observation, speed)
        if not self.task_features:
            return observation
        if task is None:
            raise ValueError("this action spec observes the task: pass its task_features")
        if _is_torch(observation):
            import torch

            return torch.cat([observation, task.to(observation.dtype)], dim=-1)
        return np.concatenate([observation, np.asarray(task, dtype=np.float32)], axis=-1).astype(np.float32)

    @property
    def _extra_observations(self) -> int:
        """What :meth:`observe` appends to the env's observation: s, then the task."""
        return int(self.observes_speed) + TASK_FEATURES * int(self.task_features)

    @property
    def env_observation_size(self) -> int:
        """Size of the env's observation in this mode: 31, and the ``path`` modes' four (``envs.rules``)."""
        from envs.rules import observation_size

        return observation_size(self.action_mode)

    @property
    def observation_size(self) -> int:
        """Size of the agent's observation (:meth:`observe`)."""
        return self.env_observation_size + self._extra_observations

    def observation_space(self, env_space: "gym.spaces.Box") -> "gym.spaces.Box":
        """The agent's observation space for the env's [31] one."""
        import gymnasium as gym

        low, high, extra = env_space.low, env_space.high, self._extra_observations
        return gym.spaces.Box(np.append(low, -np.ones(extra)).astype(np.float32),
                              np.append(high, np.ones(extra)).astype(np.float32), dtype=np.float32)

    def imitation_target(self, target_action: Array, speed: Array, null_vector: Array,
                         expert_action: Array | None = None) -> Array:
        """The agent action [..., agent_dim] that best makes the env action equal ``target_action`` [..., 3].

        Residual: the mode action is (target − expert) / residual_scale. Then "joint" takes it
        as is; "null_speed" and "null_knots" its component n·a along n (a knot: the speed
        now, as segments are short); "null_accel" the rate that moves s there in one step.
        Clipped to [−1, 1].
        """
        if self.action_mode == "null_spline":
            raise ValueError("null_spline acts once per episode: there is no per-step imitation target")
        if self.residual:
            if expert_action is None:
                raise ValueError("a residual imitation target needs the expert's action")
            target_action = (target_action - expert_action) / self.residual_scale
        if self.action_mode == "joint":
            return clip_unit(target_action)
        target_speed = (target_action[..., :3] * null_vector).sum(-1)
        if self.action_mode in PATH_MODES:
            return concatenate(clip_unit(target_speed)[..., None], clip_unit(target_action[..., 3:]))
        if self.action_mode == "null_accel":
            target_speed = (target_speed - speed) / self.null_accel_step
        return clip_unit(target_speed)[..., None]

    # ------------------------------------------------------------------ policy.json
    def to_json(self) -> dict[str, Any]:
        """The ``policy.json`` fields (with ``schema_version``)."""
        return {"schema_version": SCHEMA_VERSION, "action_mode": self.action_mode, "residual": self.residual,
                "residual_scale": self.residual_scale, "expert": {"name": self.expert, **self.expert_kwargs},
                "null_accel_step": self.null_accel_step, "knot_hold": self.knot_hold,
                "drop_observations": list(self.drop_observations), "task_features": self.task_features,
                "spline_coef": self.spline_coef, "spline_steps": self.spline_steps}

    @classmethod
    def from_json(cls, meta: dict[str, Any]) -> ActionSpec:
        """Parse ``policy.json`` (version-less files are version 1; missing keys take the defaults).

        Raises:
            ValueError: for a newer schema version, an unknown key or a bad value.
        """
        meta = dict(meta)
        version = meta.pop("schema_version", 1)
        if not isinstance(version, int) or isinstance(version, bool) or version < 1:
            raise ValueError(f"schema_version must be a positive integer, got {version!r}")
        if version > SCHEMA_VERSION:
            raise ValueError(f"policy.json has schema_version {version}, newer than this code reads "
                             f"({SCHEMA_VERSION}); update space-manipulator-rl")
        for key in INFO_KEYS:
            meta.pop(key, None)
        expert = dict(meta.pop("expert", None) or {})
        kwargs: dict[str, Any] = {}
        if expert:
            kwargs["expert"] = str(expert.pop("name", cls.expert))
            kwargs["expert_kwargs"] = expert
        known = {f.name for f in dataclasses.fields(cls)} - {"expert", "expert_kwargs"}
        unknown = sorted(set(meta) - known)
        if unknown:
            raise ValueError(f"unknown policy.json key(s) {', '.join(map(repr, unknown))} "
                             f"(schema_version {version} has: {', '.join(sorted(known | {'expert'}))})")
        if "drop_observations" in meta:
            meta["drop_observations"] = tuple(meta["drop_observations"])
        return cls(**meta, **kwargs)


class ActionDecoder:
    """The stateful NumPy user of an :class:`ActionSpec` for one MuJoCo env.

    Keeps the null speed s, the phase within a knot and the residual's expert, and turns
    the agent's actions into env actions. ``train.wrappers.ActionModeWrapper`` and
    ``policies.LearnedPolicy`` share it, so training and replay apply the same action::

        decoder.reset(env)                        # at each episode start
        agent_obs = decoder.observe(obs)          # what the agent sees
        if decoder.wants_action: a = agent(agent_obs)
        env_action = decoder.env_action(a, obs)   # then env.step(env_action)

    The mode's action is rounded to float32 (the env's action dtype) before the residual
    is added, as the env would receive it without one.

    Args:
        spec: the action's meaning.
    """

    def __init__(self, spec: ActionSpec) -> None:
        self.spec = spec
        self.expert: Policy | None = None
        if spec.residual:
            from policies import make_policy

            self.expert = make_policy(spec.expert, **spec.expert_kwargs)
        self.speed = 0.0
        self.phase = 0
        self._action: np.ndarray | None = None
        self._env: Any = None
        self._task: np.ndarray | None = None

    def reset(self, env: gym.Env) -> None:
        """Start an episode on ``env`` (any wrappers around ``SpaceManipulatorEnv``): s = 0, phase 0."""
        from policies.base import unwrap

        self._env = unwrap(env)
        self.spec.check_episode(self._env.settings.n_steps)
        if self.spec.path_axes and self.spec.path_axes != self._env.path_axes:
            raise ValueError(f"the agent's action mode {self.spec.action_mode!r} needs the env's action_mode "
                             f"{self.spec.action_mode!r}, not {self._env.settings.action_mode!r}")
        self.speed = 0.0
        self.phase = 0
        self._action = None
        task = self._env.task
        self._task = task_features(task.q0, task.displacement) if self.spec.task_features else None
        if self.expert is not None:
            self.expert.reset(env)

    @property
    def wants_action(self) -> bool:
        """Whether the next env step starts a new agent action (always, except inside a knot)."""
        return self.phase == 0

    def observe(self, observation: np.ndarray) -> np.ndarray:
        """The agent's observation for the env's ``observation`` [31] ([35] in the ``path`` modes; a null-space
        agent there sees the 31 it knows, and acts with a zero path action)."""
        observation = np.asarray(observation)[..., :self.spec.env_observation_size]
        return self.spec.observe(observation, np.float64(self.speed), self._task)

    def expert_action(self, observation: np.ndarray) -> np.ndarray | None:
        """The residual expert's env action [3] at the current state (None without a residual)."""
        return None if self.expert is None else self.expert.predict(observation)[0].astype(np.float64)

    def env_action(self, agent_action: np.ndarray | None, observation: np.ndarray) -> np.ndarray:
        """The env action [3] (float32) for this env step; advances s and the phase.

        ``agent_action`` [agent_dim] is required when :attr:`wants_action`; inside a knot it
        may be None (the knot is held).
        """
        if agent_action is not None and self.wants_action:
            action = np.asarray(agent_action, dtype=np.float64).reshape(-1)
            if action.shape != (self.spec.agent_dim,):
                raise ValueError(f"{self.spec.action_mode} agent action must have shape ({self.spec.agent_dim},), "
                                 f"got {np.shape(agent_action)}")
            if not np.all(np.isfinite(action)):
                raise ValueError(f"action contains NaN or inf: {action.tolist()}")
            self._action = action
        if self._env is None:
            raise RuntimeError("ActionDecoder: call reset(env) before env_action()")
        if self._action is None:
            raise RuntimeError("env_action: no agent action yet this episode")
        null_vector = self._env.null_vector() if self.spec.action_mode != "joint" else None
        action, speed = self.spec.mode_step(self._action, np.float64(self.speed), null_vector, self.phase)
        self.speed = float(speed)
        self.phase = (self.phase + 1) % self.spec.hold
        action = np.asarray(action, dtype=np.float32)
        if self.expert is not None:
            action = self.spec.apply_residual(action.astype(np.float64), self.expert_action(observation))
        return np.asarray(action, dtype=np.float32)

    def __getstate__(self) -> dict[str, Any]:
        # as policies.base.Policy: the bound env holds MuJoCo handles; reset(env) binds a new one
        state = self.__dict__.copy()
        state["_env"] = None
        return state
