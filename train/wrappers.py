"""Gymnasium wrappers used for training, so the same env and torque metric serve every agent.

* :class:`ActionModeWrapper`: the agent acts through an action mode of
  :mod:`policies.action_modes` (the semantics live there, shared with the model loader);
* :class:`RelativeTorqueReward`: the torque reward relative to a baseline policy's.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from policies import PseudoInverse, make_policy
from policies.action_modes import ActionDecoder, ActionSpec
from policies.base import Policy, rollout


class ActionModeWrapper(gym.Wrapper):
    """The agent's action through an :class:`~policies.action_modes.ActionSpec`.

    ``Box(-1, 1, (agent_dim,))`` actions (3 for "joint", 1 for the null modes); in the
    stateful modes ("null_accel", "null_knots") the null speed s is appended to the
    observation, ``Box`` bounds ±1. With ``residual`` the expert (a policy reading the
    simulator state) is re-bound on every reset, and a zero agent action (s stays 0)
    reproduces the expert exactly.

    One wrapper step runs ``spec.hold`` env steps ("null_knots": ``knot_hold``; fewer if
    the episode ends): rewards, their ``reward_*`` terms and ``torque_integral`` are
    summed, other info keys are the last env step's.

    Args:
        env: a ``SpaceManipulator-v0`` env (any wrappers).
        spec: what the agent's action means.
    """

    SUMMED = ("torque_integral", "reward_torque", "reward_tracking", "reward_failure")

    def __init__(self, env: gym.Env, spec: ActionSpec) -> None:
        super().__init__(env)
        self.action_spec = spec
        self.decoder = ActionDecoder(spec)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(spec.agent_dim,), dtype=np.float32)
        self.observation_space = spec.observation_space(env.observation_space)
        self._obs: np.ndarray | None = None

    @property
    def speed(self) -> float:
        """The null-speed state s [env-action units]."""
        return self.decoder.speed

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self.decoder.reset(self.env)
        self._obs = obs
        return self.decoder.observe(obs), info

    def step(self, action: np.ndarray):
        if self.action_spec.hold == 1:
            obs, reward, terminated, truncated, info = self.env.step(self.decoder.env_action(action, self._obs))
            self._obs = obs
            return self.decoder.observe(obs), reward, terminated, truncated, info
        total, sums = 0.0, dict.fromkeys(self.SUMMED, 0.0)
        for _ in range(self.action_spec.hold):
            obs, reward, terminated, truncated, info = self.env.step(self.decoder.env_action(action, self._obs))
            self._obs = obs
            total += float(reward)
            for key in sums:
                sums[key] += float(info.get(key, 0.0))
            if terminated or truncated:
                break
        return self.decoder.observe(obs), total, terminated, truncated, {**info, **sums}

    def imitation_target(self, expert: Policy) -> np.ndarray:
        """The agent action [agent_dim] that makes this wrapper apply ``expert``'s action at the current state."""
        target = expert.predict(self._obs)[0].astype(np.float64)
        null_vector = self.unwrapped.null_vector()
        return self.action_spec.imitation_target(target, np.float64(self.speed), null_vector,
                                          self.decoder.expert_action(self._obs)).astype(np.float32)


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
