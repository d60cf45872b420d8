"""Fine-tuning by gradients through the twin (analytic policy gradients).

The actor's mean action is rolled out in the differentiable twin (``envs.twin``), batched
over many training tasks, and the episode's torque relative to each task's optimum is
back-propagated through the whole closed loop into the network's weights:

    loss = mean over tasks of  log([∫Σ(√(τ² + ε²) − ε)dt + penalty(hand errors)] / τ_opt)

with the solver's penalty on hand errors past 80 % of the success limits
(``policies.optimal.ProfileSolver.objective``) and τ_opt the task's optimum in the exact twin.
With ``observation_grad`` (the default) the gradient also runs through each observation the
actor sees (the full closed-loop gradient); without it the observations are constants and the
policy is differentiated as if open loop in its inputs. The gradient through the dynamics, the
action's null vector n(q) included, is exact. A step whose loss or gradient is not finite (a
diverging task) is skipped.

The twin runs at ``control_dt``. The 50 ms tick is a poor proxy here: it scores the same agent
about 1.2 × worse than the exact 5 ms twin, and its gradients raised the exact validation score;
the score that picks the kept weights is always the exact twin's.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np
import torch

from envs.twin import Twin, TwinSettings
from policies.action_modes import ActionSpec
from policies.twin_rollout import ObservationNormalizer, policy_rollout

if TYPE_CHECKING:  # annotations only: train.config reads this module's defaults without SB3
    from stable_baselines3 import PPO


def actor_parameters(model: PPO) -> list[torch.nn.Parameter]:
    """The weights the actor's mean depends on (the critic's and log σ are left alone)."""
    policy = model.policy
    params = [*policy.mlp_extractor.policy_net.parameters(), *policy.action_net.parameters()]
    if policy.share_features_extractor or policy.features_extractor is policy.pi_features_extractor:
        params += list(policy.pi_features_extractor.parameters())
    return params


def normalizer_of(model: PPO) -> ObservationNormalizer:
    """The model's frozen VecNormalize observation transform."""
    return ObservationNormalizer.from_vec_normalize(model.get_vec_normalize_env(), model.observation_space.shape[0])


def episode_loss(smooth: torch.Tensor, final_error: torch.Tensor, max_error: torch.Tensor, settings: TwinSettings,
                 error_weight: float) -> torch.Tensor:
    """The solver's objective [B]: smooth torque plus the hand-error penalty [N·m·s]."""
    final_excess = torch.relu(final_error - 0.8 * settings.success_final_error)
    max_excess = torch.relu(max_error - 0.8 * settings.success_max_error)
    return smooth + error_weight * ((100 * final_excess) ** 2 + (100 * max_excess) ** 2)


@dataclass
class TwinGradientConfig:
    """Settings of :func:`twin_gradient`.

    Args:
        steps: gradient steps (each one batched rollout and its backward pass).
        batch: training tasks per step.
        learning_rate: Adam's step size (cosine-annealed to a tenth).
        control_dt: the training twin's tick [s].
        grad_clip: gradient norm clip.
        error_weight: penalty weight of :func:`episode_loss`.
        eval_every: validate every N steps (and at the end), keeping the best weights.
        observation_grad: differentiate the observations too (the full closed-loop gradient).
        seed: task sampling seed.
    """

    steps: int = 300
    batch: int = 256
    learning_rate: float = 3e-5
    control_dt: float = 0.05
    grad_clip: float = 1.0
    error_weight: float = 1e3
    eval_every: int = 25
    observation_grad: bool = True
    seed: int = 0


def twin_gradient(model: PPO, spec: ActionSpec, train_seeds: np.ndarray, train_reference: np.ndarray,
                  config: TwinGradientConfig, validate: Callable[[], float], settings: TwinSettings | None = None,
                  compile: bool = True, log: Callable[[str], None] = print) -> dict[str, float]:
    """Train the actor by gradients through the twin; keep the weights with the best ``validate()``.

    Args:
        model: the PPO whose actor is trained (its VecNormalize statistics stay fixed).
        spec: the agent's action (stateless, non-residual).
        train_seeds: [N] training-task seeds; ``train_reference`` [N] a torque scale per task
            [N·m·s] (e.g. its optimum's): the loss is the mean log of cost / scale.
        config: :class:`TwinGradientConfig`.
        validate: a score of the current actor, lower is better (e.g. the median ratio to
            the optimum on validation tasks in the exact twin).
        settings: the env settings (the training twin takes ``config.control_dt``).

    Returns:
        metrics for ``metadata.json``.
    """
    settings = settings or TwinSettings()
    twin = Twin(settings=settings.with_tick(config.control_dt), compile=compile)
    normalizer = normalizer_of(model)
    params = actor_parameters(model)
    optimizer = torch.optim.Adam(params, lr=config.learning_rate)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, max(config.steps, 1),
                                                          eta_min=config.learning_rate / 10)
    rng = np.random.default_rng(config.seed)
    reference = torch.as_tensor(train_reference, dtype=torch.float64)
    best_score, best_state = validate(), _actor_state(params)
    first_score = best_score
    log(f"twin gradients: start, validation score {best_score:.4f}")
    started = time.perf_counter()
    losses: list[float] = []
    skipped = 0
    for step in range(1, config.steps + 1):
        idx = rng.choice(len(train_seeds), size=config.batch, replace=False)
        tasks = twin.tasks_from_seeds([int(s) for s in train_seeds[idx]])
        out = policy_rollout(model.policy, spec, normalizer, twin, tasks, grad=True,
                             observation_grad=config.observation_grad)
        cost = episode_loss(out.smooth_torque, out.final_error, out.max_error, twin.settings, config.error_weight)
        loss = torch.log(cost / reference[idx]).mean()
        optimizer.zero_grad()
        loss.backward()
        norm = torch.nn.utils.clip_grad_norm_(params, config.grad_clip)
        if torch.isfinite(loss) and torch.isfinite(norm):
            optimizer.step()
            losses.append(loss.item())
        else:  # a non-finite loss or gradient (a diverging task) would turn every weight into NaN
            skipped += 1
        schedule.step()
        if step % config.eval_every == 0 or step == config.steps:
            score = validate()
            if score < best_score:
                best_score, best_state = score, _actor_state(params)
            log(f"twin gradients: step {step}/{config.steps}, loss {np.mean(losses[-config.eval_every:]):.4f}, "
                f"validation score {score:.4f} (best {best_score:.4f}), {skipped} non-finite steps skipped, "
                f"{time.perf_counter() - started:.0f} s")
    _load_actor_state(params, best_state)
    return {"twin_gradient_steps": float(config.steps), "twin_gradient_first_score": float(first_score),
            "twin_gradient_best_score": float(best_score), "twin_gradient_skipped_steps": float(skipped),
            "twin_gradient_seconds": time.perf_counter() - started}


def _actor_state(params: list[torch.nn.Parameter]) -> list[torch.Tensor]:
    return [p.detach().clone() for p in params]


def _load_actor_state(params: list[torch.nn.Parameter], state: list[torch.Tensor]) -> None:
    with torch.no_grad():
        for p, value in zip(params, state):
            p.copy_(value)
