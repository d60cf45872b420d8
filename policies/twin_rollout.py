"""A trained SB3 actor driving the twin: what the twin-gradient stage trains and the planner plans with.

:func:`policy_rollout` rolls the actor's mean action out in a batched ``envs.twin.Twin``
with the same semantics as ``policies.LearnedPolicy`` in MuJoCo: the env's observations
(``envs.twin_vector.observe``), the agent's view of them and its action mode
(``policies.action_modes.ActionSpec``), and VecNormalize's frozen observation statistics
(:class:`ObservationNormalizer`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from envs.twin import Twin, TwinTasks
from envs.twin_vector import observe
from policies.action_modes import ActionSpec, task_features


@dataclass
class ObservationNormalizer:
    """VecNormalize's observation transform on tensors: clip((o − mean)/√(var + ε), ±clip)."""

    mean: torch.Tensor
    std: torch.Tensor
    clip: float

    @classmethod
    def from_vec_normalize(cls, vec: Any, size: int) -> "ObservationNormalizer":
        """From a VecNormalize (or None: the identity) for observations of ``size``."""
        if vec is None or not vec.norm_obs:
            return cls(torch.zeros(size), torch.ones(size), float("inf"))
        return cls.from_stats(vec.obs_rms.mean, vec.obs_rms.var, vec.epsilon, vec.clip_obs)

    @classmethod
    def from_stats(cls, mean: np.ndarray, var: np.ndarray, epsilon: float, clip: float) -> "ObservationNormalizer":
        """From running statistics (mean, var [obs]), VecNormalize's ε and clip."""
        return cls(torch.as_tensor(mean, dtype=torch.float32),
                   torch.as_tensor(np.sqrt(var + epsilon), dtype=torch.float32), float(clip))

    def __call__(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.clamp((obs.to(torch.float32) - self.mean) / self.std, -self.clip, self.clip)


def actor_mean(policy: Any, obs: torch.Tensor) -> torch.Tensor:
    """The mean action [B×action_dim] of an SB3 ``ActorCriticPolicy`` for normalized observations."""
    features = policy.extract_features(obs, policy.pi_features_extractor)
    return policy.action_net(policy.mlp_extractor.forward_actor(features))


@dataclass
class PolicyOutcome:
    """A twin rollout of an actor ([B] tensors; torques [N·m·s], errors [m]).

    ``speeds`` [B×T] is the null speed of each agent step's env action along n (rad/s).
    """

    torque: torch.Tensor
    smooth_torque: torch.Tensor
    final_error: torch.Tensor
    max_error: torch.Tensor
    success: torch.Tensor
    speeds: torch.Tensor


def require_twin_spec(spec: ActionSpec) -> None:
    """Raise ``ValueError`` unless :func:`policy_rollout` runs ``spec``: a non-residual mode (the
    expert reads the MuJoCo simulator) with one env step per agent action (not "null_knots")."""
    if spec.residual:
        raise ValueError("twin rollouts support the non-residual action modes")
    if spec.hold != 1:
        raise ValueError("twin rollouts support one env step per agent action (not null_knots)")


def policy_rollout(policy: Any, spec: ActionSpec, normalizer: ObservationNormalizer, twin: Twin, tasks: TwinTasks,
                   grad: bool = False, observation_grad: bool = False) -> PolicyOutcome:
    """Roll the actor's mean out in ``twin`` on ``tasks`` (non-residual modes).

    With ``grad``, the outcome is differentiable w.r.t. the actor's weights through the whole
    closed loop; ``observation_grad`` also differentiates the observations the actor sees (else
    they are computed from the state without gradient, and only the action's effect on the
    dynamics, the mode's own state s and the null vector n(q) carry gradient).
    """
    require_twin_spec(spec)
    state = twin.reset(tasks)
    task = task_features(tasks.q_start, tasks.delta) if spec.task_features else None
    speed = torch.zeros(tasks.size, dtype=torch.float64)
    smooth = torch.zeros(tasks.size, dtype=torch.float64)
    error = torch.zeros(tasks.size, dtype=torch.float64)
    speeds = []
    with torch.set_grad_enabled(grad):
        while not bool(twin.done(state).all()):
            with torch.set_grad_enabled(grad and observation_grad):
                obs = spec.observe(observe(twin, state, tasks), speed, task)
            mean = actor_mean(policy, normalizer(obs)).to(torch.float64)
            n = twin.null_vector(state)
            action, speed = spec.mode_step(mean, speed, n)
            speeds.append((action * n).sum(1) * twin.settings.nu_max)
            active = ~twin.done(state)
            state, result = twin.step(state, tasks, action)
            smooth = smooth + result.smooth_torque
            error = torch.where(active, result.error, error)
    cfg = twin.settings
    success = state.alive & (error < cfg.success_final_error) & (state.max_error <= cfg.success_max_error)
    return PolicyOutcome(torque=state.torque, smooth_torque=smooth, final_error=error, max_error=state.max_error,
                         success=success, speeds=torch.stack(speeds, 1))
