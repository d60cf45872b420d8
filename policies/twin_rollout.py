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

from envs.rules import OBS_NULL, OBS_SIZE
from envs.twin import Twin
from policies import compiled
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
    ``path_actions`` [B×T×path_axes] the ``path`` modes' path action of each step (None in the others);
    ``observations`` [B×T×31] the env observations the actor acted on (with ``keep_observations``).
    """

    torque: np.ndarray
    smooth_torque: np.ndarray
    final_error: np.ndarray
    max_error: np.ndarray
    success: np.ndarray
    speeds: np.ndarray
    observations: np.ndarray | None = None
    path_actions: np.ndarray | None = None

    @property
    def plans(self) -> np.ndarray:
        """The rollout as plans of the env's channels: ``speeds`` [B×T], or [B×T×C] with the path action after the
        null speed (``policies.optimal.policy.plan_actions`` replays them)."""
        if self.path_actions is None:
            return self.speeds
        return np.concatenate([self.speeds[..., None], self.path_actions], -1)


def require_twin_spec(spec: ActionSpec) -> None:
    """Raise ``ValueError`` unless :func:`policy_rollout` runs ``spec``: a non-residual mode (the expert
    reads the MuJoCo simulator) with one env step per agent action (not "null_knots")."""
    if spec.residual:
        raise ValueError("twin rollouts support the non-residual action modes")
    if spec.hold != 1:
        raise ValueError("twin rollouts support one env step per agent action (not null_knots)")


@dataclass(frozen=True)
class CompiledActor:
    """An SB3 actor's deterministic action as arrays for ``policies.compiled.rollout_actors``: the whole twin
    episode, network included, in one compiled call (float64; the torch actor runs float32).

    ``weights`` / ``biases``: the layers [out × in] / [out], the action head last; ``keep`` [31] 0 where
    the agent drops an observation; ``mean``, ``std`` [agent observation] and ``clip``: VecNormalize's.
    """

    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    activation: int
    squash: bool
    keep: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    clip: float
    use_task: bool

    @staticmethod
    def unsupported(policy: Any, spec: ActionSpec) -> str | None:
        """Why :meth:`from_policy` cannot compile ``policy`` with ``spec`` (None: it can)."""
        if spec.action_mode != "null_speed" or spec.residual or spec.observes_speed:
            return "the compiled rollout runs the non-residual 'null_speed' mode"
        if hasattr(policy, "action_net"):
            if type(policy.features_extractor).__name__ != "FlattenExtractor" or policy.squash_output:
                return "a PPO policy with a flatten extractor and no squashed output"
            layers = list(policy.mlp_extractor.policy_net)
        elif hasattr(policy, "actor") and hasattr(policy.actor, "latent_pi"):
            if getattr(policy.actor, "use_sde", False):
                return "a SAC actor without gSDE"
            layers = list(policy.actor.latent_pi)
        else:
            return f"an MLP actor of PPO or SAC, not {type(policy).__name__}"
        kinds = {type(layer) for layer in layers if not isinstance(layer, torch.nn.Linear)}
        if len(kinds) > 1 or not kinds <= {torch.nn.Tanh, torch.nn.ReLU}:
            return "an MLP with one activation, Tanh or ReLU"
        return None

    @classmethod
    def from_policy(cls, policy: Any, spec: ActionSpec, normalizer: ObservationNormalizer) -> "CompiledActor":
        """From a PPO ``ActorCriticPolicy`` or a SAC policy (raises ``ValueError`` for others)."""
        reason = cls.unsupported(policy, spec)
        if reason:
            raise ValueError(reason)
        if hasattr(policy, "action_net"):
            layers, head, squash = list(policy.mlp_extractor.policy_net), policy.action_net, False
        else:
            layers, head, squash = list(policy.actor.latent_pi), policy.actor.mu, True
        linear = [layer for layer in layers if isinstance(layer, torch.nn.Linear)] + [head]
        activation = (compiled.ACTIVATION_RELU if any(isinstance(layer, torch.nn.ReLU) for layer in layers)
                      else compiled.ACTIVATION_TANH)
        weights = tuple(np.ascontiguousarray(layer.weight.detach().double().numpy()) for layer in linear)
        biases = tuple(np.ascontiguousarray(layer.bias.detach().double().numpy()) for layer in linear)
        keep = np.ones(OBS_SIZE)
        keep[list(spec.drop_observations)] = 0.0
        return cls(weights, biases, activation, squash, keep, normalizer.mean.astype(np.float64),
                   normalizer.std.astype(np.float64), float(normalizer.clip), bool(spec.task_features))

    def rollout(self, twin: Twin, tasks: np.ndarray, states: np.ndarray | None = None) -> tuple[Any, np.ndarray]:
        """(``twin.outcome``, the null speeds [B × n_steps] rad/s) of the rows run to their ends."""
        states = twin.reset(tasks) if states is None else states
        speeds = np.zeros((len(tasks), twin.n_steps))
        compiled.rollout_actors(twin.chain, twin.loop, tasks, states, self.weights, self.biases, self.activation,
                                self.squash, self.keep, self.mean, self.std, self.clip, self.use_task, speeds)
        return twin.outcome(states), speeds


def policy_rollout(policy: Any, spec: ActionSpec, normalizer: ObservationNormalizer, twin: Twin, tasks: np.ndarray,
                   states: np.ndarray | None = None, keep_observations: bool = False) -> PolicyOutcome:
    """Roll the actor's mean out on ``twin`` over ``tasks`` [B] (from their starts, or ``states``,
    advanced in place) to the episodes' ends: in one compiled call where :class:`CompiledActor` runs
    the actor and no observations are kept, else a Python loop of batched torch calls."""
    require_twin_spec(spec)
    states = twin.reset(tasks) if states is None else states
    if not keep_observations and CompiledActor.unsupported(policy, spec) is None:
        out, speeds = CompiledActor.from_policy(policy, spec, normalizer).rollout(twin, tasks, states)
        return PolicyOutcome(torque=out.torque, smooth_torque=out.smooth_torque, final_error=out.final_error,
                             max_error=out.max_error, success=out.success, speeds=speeds)
    task = task_features(tasks["q_start"], tasks["delta"]) if spec.task_features else None
    B, nu_max = len(tasks), twin.settings.nu_max
    speed = np.zeros(B)
    speeds = np.zeros((B, twin.n_steps))
    path = np.zeros((B, twin.n_steps, twin.channels - 1))
    kept = []
    while not twin.done(states).all():
        active = ~twin.done(states)
        obs, _ = twin.observe(states, tasks)
        if keep_observations:
            kept.append(obs)
        mean = actor_actions(policy, normalizer(spec.observe(obs.astype(np.float32), speed, task)))
        n = obs[:, OBS_NULL:OBS_NULL + 3]
        action, speed = spec.mode_step(mean, speed, n)
        action = np.asarray(action, dtype=np.float32).astype(np.float64)  # the env's action dtype, as in MuJoCo
        k = np.minimum(states["step"], twin.n_steps - 1)
        speeds[active, k[active]] = (action[:, :3] * n).sum(1)[active] * nu_max
        if path.shape[2] and action.shape[1] > 3:  # a null-space agent's path action is zero (the twin's step)
            path[active, k[active]] = action[active, 3:3 + path.shape[2]]
        twin.step(states, tasks, action, active)
    out = twin.outcome(states)
    return PolicyOutcome(torque=out.torque, smooth_torque=out.smooth_torque, final_error=out.final_error,
                         max_error=out.max_error, success=out.success, speeds=speeds,
                         observations=np.stack(kept, 1) if keep_observations else None,
                         path_actions=path if path.shape[2] else None)
