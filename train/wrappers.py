"""Gymnasium wrappers used for training, so the same env and torque metric serve every agent."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from policies import PseudoInverse, make_policy
from policies.base import rollout
from policies.learned import append_null_speed, integrate_null_speed, knot_speed


class ResidualActionWrapper(gym.ActionWrapper):
    """Env action = expert action + ``scale`` · agent action, clipped to [−1, 1].

    The expert (default: the DME expert) reads the simulator state, so it is re-bound
    on every reset. The agent's action space stays ``Box(-1, 1, (3,))``; a zero agent
    action reproduces the expert exactly.

    Args:
        env: a ``SpaceManipulator-v0`` env (any wrappers).
        expert: policy spec for :func:`policies.make_policy`, e.g. ``"dme"`` or ``"pinv"``.
        scale: residual authority, in units of the env action.
        expert_kwargs: constructor arguments for the expert.
    """

    def __init__(self, env: gym.Env, expert: str = "dme", scale: float = 0.5,
                 expert_kwargs: dict[str, Any] | None = None) -> None:
        super().__init__(env)
        if not np.isfinite(scale) or scale <= 0:
            raise ValueError(f"residual scale must be positive, got {scale!r}")
        self.expert_spec = expert
        self.expert_kwargs = dict(expert_kwargs or {})
        self.expert = make_policy(expert, **self.expert_kwargs)
        self.scale = float(scale)
        self._obs: np.ndarray | None = None

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self.expert.reset(self.env)
        self._obs = obs
        return obs, info

    def step(self, action: np.ndarray):
        obs, reward, terminated, truncated, info = super().step(action)
        self._obs = obs
        return obs, reward, terminated, truncated, info

    def action(self, action: np.ndarray) -> np.ndarray:
        action = np.asarray(action, dtype=np.float64)
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action contains NaN or inf: {action.tolist()}")
        expert_action, _ = self.expert.predict(self._obs)
        return np.clip(expert_action + self.scale * np.clip(action, -1.0, 1.0), -1.0, 1.0).astype(np.float32)

    def metadata_for_loader(self) -> dict[str, Any]:
        """What ``policies.LearnedPolicy`` needs to rebuild the same action."""
        return {"residual": True, "residual_scale": self.scale, "expert": {"name": self.expert_spec, **self.expert_kwargs}}


class NullSpeedActionWrapper(gym.ActionWrapper):
    """A 1-D action: the null-space speed s along the unit null vector n of J*.

    Env action = s·n (then scaled by ν_max inside the env), so the agent explores only
    the one direction that moves the arm without moving the hand. ``Box(-1, 1, (1,))``.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def action(self, action: np.ndarray) -> np.ndarray:
        speed = float(np.clip(np.asarray(action, dtype=np.float64).reshape(-1)[0], -1.0, 1.0))
        if not np.isfinite(speed):
            raise ValueError(f"action contains NaN or inf: {action!r}")
        return (speed * self.env.unwrapped.null_vector()).astype(np.float32)


class RelativeTorqueReward(gym.Wrapper):
    """Torque reward relative to a baseline policy on the same task.

    At every reset a private copy of the env replays the task with the baseline policy
    (default the zero action, pinv) and records its per-step torque τᵇ_k and its
    ``episode_torque`` Tᵇ. The torque term then becomes

    * ``per_step=False``: ``−scale · torque_integral_k / Tᵇ``, so an episode's torque
      return is −scale × (torque ratio to the baseline);
    * ``per_step=True``: ``−scale · (torque_integral_k − τᵇ_k) / Tᵇ``, the torque saved
      against the baseline at the same agent step. The episode sum differs from the
      first form only by the task's constant ``scale``, so the optimum is the same, but
      the baseline's own cost-to-go is zero everywhere: the critic need not learn how
      expensive each random task is, and the advantage carries only what the agent
      changed (a counterfactual baseline).

    ``normalizer`` replaces Tᵇ in the denominator by a constant [N·m·s]. Dividing by Tᵇ
    magnifies exploration on cheap tasks (rate noise of σ = 0.3 on the ``rns`` expert cost
    ×15 on random task 0, Tᵇ = 12.6 N·m·s, but ×1.15 on task 7, Tᵇ = 352), so a few cheap
    tasks dominate the gradient; a constant keeps every task's torque on one absolute scale.

    Tracking and failure terms are kept, and the new term is in ``info["reward_torque"]``.
    ``info["baseline_torque"]`` is Tᵇ (also ``info["pinv_torque"]`` when the baseline is pinv).

    Args:
        env: a ``SpaceManipulator-v0`` env (any wrappers).
        scale: return of a baseline-equivalent episode's torque [unitless].
        baseline: policy spec for :func:`policies.make_policy` (``pinv``, ``rns``, … or ``ppo:PATH``).
        per_step: subtract the baseline's torque at the same step.
        normalizer: constant denominator [N·m·s] instead of Tᵇ (None: Tᵇ).
    """

    def __init__(self, env: gym.Env, scale: float = 100.0, baseline: str = "pinv", per_step: bool = False,
                 normalizer: float | None = None) -> None:
        super().__init__(env)
        if not np.isfinite(scale) or scale <= 0:
            raise ValueError(f"relative reward scale must be positive, got {scale!r}")
        if normalizer is not None and (not np.isfinite(normalizer) or normalizer <= 0):
            raise ValueError(f"relative reward normalizer must be positive, got {normalizer!r}")
        base = env.unwrapped
        self.scale = float(scale)
        self.normalizer = None if normalizer is None else float(normalizer)
        self.baseline_spec = baseline
        self.baseline = PseudoInverse() if baseline == "pinv" else make_policy(baseline)
        self.per_step = bool(per_step)
        self._shadow = type(base)(**{**base.constructor_kwargs, "render_mode": None})
        self.baseline_torque = 1.0
        self.baseline_steps: list[float] = []
        self._step = 0

    @property
    def pinv_torque(self) -> float:
        if self.baseline_spec != "pinv":
            raise AttributeError("pinv_torque: the baseline is not pinv; use baseline_torque")
        return self.baseline_torque

    def _replay_baseline(self, options: dict[str, Any]) -> None:
        steps: list[float] = []
        info = rollout(self._shadow, self.baseline, options,
                       on_step=lambda step_info: steps.append(float(step_info["torque_integral"])))
        self.baseline_steps = steps
        self.baseline_torque = max(float(info["episode_torque"]), 1e-9)

    def _extra_info(self) -> dict[str, float]:
        extra = {"baseline_torque": self.baseline_torque}
        if self.baseline_spec == "pinv":
            extra["pinv_torque"] = self.baseline_torque
        return extra

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        task = self.env.unwrapped.task
        self._replay_baseline({"q0": task.q0, "target": task.target})
        self._step = 0
        info.update(self._extra_info())
        return obs, info

    def step(self, action: np.ndarray):
        obs, reward, terminated, truncated, info = self.env.step(action)
        torque = info["torque_integral"]
        if self.per_step and self._step < len(self.baseline_steps):
            torque = torque - self.baseline_steps[self._step]
        self._step += 1
        relative = -self.scale * torque / (self.normalizer or self.baseline_torque)
        reward = reward - info["reward_torque"] + relative
        info = {**info, "reward_torque": relative, **self._extra_info()}
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        self._shadow.close()
        super().close()


class _NullSpeedStateWrapper(gym.Wrapper):
    """Shared part of the 1-D null-space actions that keep a null speed s [env-action units]:
    ``Box(-1, 1, (1,))`` actions, s reset to 0, and s appended to the observation."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.speed = 0.0
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        low, high = env.observation_space.low, env.observation_space.high
        self.observation_space = gym.spaces.Box(np.append(low, -1.0).astype(np.float32),
                                                np.append(high, 1.0).astype(np.float32), dtype=np.float32)

    def _observe(self, obs: np.ndarray) -> np.ndarray:
        return append_null_speed(obs, self.speed)

    @staticmethod
    def _scalar(action: np.ndarray) -> float:
        value = np.asarray(action, dtype=np.float64).reshape(-1)[0]
        if not np.isfinite(value):
            raise ValueError(f"action contains NaN or inf: {action!r}")
        return float(value)

    def reset(self, **kwargs: Any):
        self.speed = 0.0
        obs, info = self.env.reset(**kwargs)
        return self._observe(obs), info


class NullAccelerationActionWrapper(_NullSpeedStateWrapper):
    """A 1-D action that *changes* the null-space speed: s ← clip(s + step·a, ±1).

    Env action = s·n. Exploration noise then perturbs the null acceleration, not the
    speed: white noise on a speed command costs large torque (the arm's null-space
    inertia is large and the env ramps each change over one agent step), while the same
    noise on its rate keeps the commanded motion smooth. ``Box(-1, 1, (1,))``; s starts
    at 0 on every reset. The integrator state s is appended to the observation (the
    agent cannot tell it apart from an expert's action otherwise).

    Args:
        env: a ``SpaceManipulator-v0`` env (any wrappers).
        step: largest change of s per agent step, in env-action units (× ν_max rad/s).
    """

    def __init__(self, env: gym.Env, step: float = 0.03) -> None:
        super().__init__(env)
        if not np.isfinite(step) or step <= 0:
            raise ValueError(f"null acceleration step must be positive, got {step!r}")
        self.step_size = float(step)

    def step(self, action: np.ndarray):
        self.speed = integrate_null_speed(self.speed, self._scalar(action), self.step_size)
        env_action = (self.speed * self.env.unwrapped.null_vector()).astype(np.float32)
        obs, reward, terminated, truncated, info = self.env.step(env_action)
        return self._observe(obs), reward, terminated, truncated, info


class NullSpeedKnotWrapper(_NullSpeedStateWrapper):
    """A 1-D action every ``hold`` env steps: the next knot of a piecewise-linear null speed.

    The agent picks κ ∈ [−1, 1] (env-action units, × ν_max rad/s); over the next ``hold``
    env steps the null speed ramps linearly from its current value s to κ, and the env
    action is s·n at each step. So the agent chooses a linear spline of the null speed
    on-line, one knot per ``hold × agent_dt`` seconds, the same family as the off-line
    optimum's profile; exploration noise on a knot perturbs a whole segment smoothly,
    and segments of one episode can explore the large (≈ 0.5 rad/s), sustained null
    motions that reconfigure the arm, which per-step noise on a rate cannot reach.

    One wrapper step runs up to ``hold`` env steps (fewer if the episode ends): rewards,
    their ``reward_*`` terms and ``torque_integral`` are summed, other info keys are the
    last step's. The integrator state s is appended to the observation.
    ``Box(-1, 1, (1,))``; s starts at 0 on every reset.

    Args:
        env: a ``SpaceManipulator-v0`` env (any wrappers).
        hold: env steps per knot (≥ 1).
    """

    SUMMED = ("torque_integral", "reward_torque", "reward_tracking", "reward_failure")

    def __init__(self, env: gym.Env, hold: int = 10) -> None:
        super().__init__(env)
        if int(hold) != hold or hold < 1:
            raise ValueError(f"knot hold must be a positive integer number of env steps, got {hold!r}")
        self.hold = int(hold)

    def step(self, action: np.ndarray):
        knot, start = float(np.clip(self._scalar(action), -1.0, 1.0)), self.speed
        total = 0.0
        sums = dict.fromkeys(self.SUMMED, 0.0)
        for i in range(1, self.hold + 1):
            self.speed = knot_speed(start, knot, i, self.hold)
            obs, reward, terminated, truncated, info = self.env.step(
                (self.speed * self.env.unwrapped.null_vector()).astype(np.float32))
            total += float(reward)
            for key in sums:
                sums[key] += float(info.get(key, 0.0))
            if terminated or truncated:
                break
        info = {**info, **sums}
        return self._observe(obs), total, terminated, truncated, info
