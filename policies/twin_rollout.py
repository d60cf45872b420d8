"""A trained SB3 actor driving the twin: what DAgger, the stages' validation and ``mpc``'s first plan use.

:func:`policy_rollout` rolls the actor's mean action out on a batched ``envs.twin.Twin`` with the same
semantics as ``policies.LearnedPolicy`` in MuJoCo: the env's observations (``Twin.observe``, the
kernel's), the agent's view of them and its action mode (``policies.action_modes.ActionSpec``), and
VecNormalize's frozen observation statistics (:class:`ObservationNormalizer`). The twin steps in
compiled code; torch only evaluates the network, one batched call per agent step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from envs.twin import Twin
from policies.action_modes import ActionSpec, task_features


@dataclass
class ObservationNormalizer:
    """VecNormalize's observation transform: clip((o − mean)/√(var + ε), ±clip), float32."""

    mean: np.ndarray
    std: np.ndarray
    clip: float

    @classmethod
    def from_vec_normalize(cls, vec: Any, size: int) -> "ObservationNormalizer":
        """From a VecNormalize (or None: the identity) for observations of ``size``."""
        if vec is None or not vec.norm_obs:
            return cls(np.zeros(size, np.float32), np.ones(size, np.float32), float("inf"))
        return cls.from_stats(vec.obs_rms.mean, vec.obs_rms.var, vec.epsilon, vec.clip_obs)

    @classmethod
    def from_stats(cls, mean: np.ndarray, var: np.ndarray, epsilon: float, clip: float) -> "ObservationNormalizer":
        """From running statistics (mean, var [obs]), VecNormalize's ε and clip."""
        return cls(np.asarray(mean, dtype=np.float32), np.sqrt(np.asarray(var) + epsilon).astype(np.float32),
                   float(clip))

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.clip((np.asarray(obs, dtype=np.float32) - self.mean) / self.std, -self.clip, self.clip)


def actor_mean(policy: Any, obs: torch.Tensor) -> torch.Tensor:
    """The deterministic action [B×action_dim] of an SB3 policy for normalized observations: an
    ``ActorCriticPolicy``'s (PPO) Gaussian mean, or a SAC actor's squashed mean."""
    if hasattr(policy, "action_net"):
        features = policy.extract_features(obs, policy.pi_features_extractor)
        return policy.action_net(policy.mlp_extractor.forward_actor(features))
    return policy.actor(obs, deterministic=True)


def actor_parameters(policy: Any) -> list[torch.nn.Parameter]:
    """What :func:`actor_mean` depends on, and the exploration it adds: an ``ActorCriticPolicy``'s policy
    network, action head and log σ, or a SAC actor's parameters. The one list the cloning fits and the
    critic's warm-up holds still."""
    if hasattr(policy, "action_net"):
        return [*policy.mlp_extractor.policy_net.parameters(), *policy.action_net.parameters(), policy.log_std]
    return list(policy.actor.parameters())


def actor_actions(policy: Any, normalized: np.ndarray) -> np.ndarray:
    """:func:`actor_mean` of NumPy observations [B×obs] (float32), as float64 [B×action_dim], no gradient."""
    with torch.no_grad():
        return actor_mean(policy, torch.as_tensor(normalized)).numpy().astype(np.float64)


@dataclass
class PolicyOutcome:
    """A twin rollout of an actor ([B] arrays; torques [N·m·s], errors [m]).

    ``speeds`` [B×T] is the null speed of each agent step's env action along n (rad/s);
    ``observations`` [B×T×31] the env observations the actor acted on (with ``keep_observations``).
    """

    torque: np.ndarray
    smooth_torque: np.ndarray
    final_error: np.ndarray
    max_error: np.ndarray
    success: np.ndarray
    speeds: np.ndarray
    observations: np.ndarray | None = None


def require_twin_spec(spec: ActionSpec) -> None:
    """Raise ``ValueError`` unless :func:`policy_rollout` runs ``spec``: a non-residual mode (the expert
    reads the MuJoCo simulator) with one env step per agent action (not "null_knots")."""
    if spec.residual:
        raise ValueError("twin rollouts support the non-residual action modes")
    if spec.hold != 1:
        raise ValueError("twin rollouts support one env step per agent action (not null_knots)")


def policy_rollout(policy: Any, spec: ActionSpec, normalizer: ObservationNormalizer, twin: Twin, tasks: np.ndarray,
                   states: np.ndarray | None = None, keep_observations: bool = False) -> PolicyOutcome:
    """Roll the actor's mean out on ``twin`` over ``tasks`` [B] (from their starts, or ``states``,
    advanced in place) to the episodes' ends."""
    require_twin_spec(spec)
    states = twin.reset(tasks) if states is None else states
    task = task_features(tasks["q_start"], tasks["delta"]) if spec.task_features else None
    B, nu_max = len(tasks), twin.settings.nu_max
    speed = np.zeros(B)
    speeds = np.zeros((B, twin.n_steps))
    kept = []
    while not twin.done(states).all():
        active = ~twin.done(states)
        obs, _ = twin.observe(states, tasks)
        if keep_observations:
            kept.append(obs)
        mean = actor_actions(policy, normalizer(spec.observe(obs.astype(np.float32), speed, task)))
        n = obs[:, 23:26]
        action, speed = spec.mode_step(mean, speed, n)
        action = np.asarray(action, dtype=np.float32).astype(np.float64)  # the env's action dtype, as in MuJoCo
        k = np.minimum(states["step"], twin.n_steps - 1)
        speeds[active, k[active]] = (action * n).sum(1)[active] * nu_max
        twin.step(states, tasks, action, active)
    out = twin.outcome(states)
    return PolicyOutcome(torque=out.torque, smooth_torque=out.smooth_torque, final_error=out.final_error,
                         max_error=out.max_error, success=out.success, speeds=speeds,
                         observations=np.stack(kept, 1) if keep_observations else None)
