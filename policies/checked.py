"""``ppo-checked``: the learned agent, checked on the twin before the arm moves.

At the episode's start, from the measured MuJoCo state (``Twin.state_from_env``), candidates run
the whole episode on the twin, forward only, and the one the exact twin scores lowest among those
it scores successful drives the env for the whole episode (``pinv`` where none succeeds):

* the network itself, closed loop (one compiled call, ``policies.twin_rollout.CompiledActor``);
* ``pinv`` (the zero profile) and ``rns`` (its law's profile on the twin), both scored exactly
  without plan heads;
* with plan heads (``policies.plan_heads``), their K whole-episode plans: these, pinv's and rns's
  profiles are ranked on the 50 ms twin (about 0.04 ms each, 0.2 % from the exact torque), and the
  best ``exact_heads`` of them are scored on the exact twin beside the network.

A network of the ``path`` modes is checked in its mode (the env is made with its ``env_kwargs``): the
laws and the plans act there with a zero path action, and the network is rolled out on the twin with
one batched torch call per agent step instead of the compiled call.

No solver iterations: a few forward rollouts, a few ms in all (``decision_seconds``). The network
and the analytic laws act closed loop as ``ppo``, ``pinv`` and ``rns`` do; a head's plan is
replayed as ``optimal`` replays the optimum (s_k n(q_k)/ν_max).
"""

from __future__ import annotations

import os
import time
from typing import Any

import gymnasium as gym
import numpy as np

from envs.twin import Twin
from policies.base import Policy, unwrap
from policies.learned import DEFAULT_MODEL_DIR, LearnedPolicy
from policies.optimal import NullProfilePolicy, agent_step_basis
from policies.pinv import PseudoInverse
from policies.plan_heads import DEFAULT_HEADS, PlanHeads
from policies.reaction_null_space import ReactionNullSpace

#: The candidates besides the heads, in the order that breaks a tie (the network first).
CANDIDATES = ("network", "pinv", "rns")
#: The tick [s] the heads' plans are ranked on.
RANKING_DT = 0.05


class CheckedNetwork(Policy):
    """A learned agent with a start-of-episode check on the twin (see the module docstring).

    Args:
        path: the learned agent's model folder (default: the shipped ``ppo``).
        heads: plan heads (an ``.npz`` of ``python -m train.plan_heads``; default: the shipped ones if
            present; "" for none).
        exact_heads: with heads, how many of the plans (pinv's, rns's and the heads'), best first on the
            50 ms twin, the exact twin scores.

    Attributes:
        choice: the candidate driving the current episode ("network", "pinv", "rns" or "head<i>").
        twin_torque: each exactly scored candidate's twin torque [N·m·s] this episode (+inf where the
            twin scores it unsuccessful).
        decision_seconds: the check's wall time, one entry per episode [s].
    """

    name = "ppo-checked"

    def __init__(self, path: str = DEFAULT_MODEL_DIR, heads: str | None = None, exact_heads: int = 2) -> None:
        super().__init__()
        from policies.twin_rollout import CompiledActor, require_twin_spec

        self.network = LearnedPolicy(path)
        self.env_kwargs = dict(getattr(self.network, "env_kwargs", {}))  # a path-mode network: in its mode
        try:
            require_twin_spec(self.network.spec)
            self.actor = None if self.network.spec.path_axes else CompiledActor.from_policy(
                self.network.model.policy, self.network.spec, self.network.twin_normalizer())
        except ValueError as err:
            raise ValueError(f"ppo-checked cannot check {self.network.path} on the twin: {err}") from None
        if heads is None:
            heads = DEFAULT_HEADS if os.path.isfile(DEFAULT_HEADS) else ""
        self.heads = PlanHeads.load(heads) if heads else None
        if isinstance(exact_heads, bool) or not isinstance(exact_heads, int) or exact_heads < 1:
            raise ValueError(f"exact_heads must be a positive integer, got {exact_heads!r}")
        self.exact_heads = exact_heads
        self.fallbacks: dict[str, Policy] = {"pinv": PseudoInverse(), "rns": ReactionNullSpace()}
        self.choice = ""
        self.twin_torque: dict[str, float] = {}
        self.decision_seconds: list[float] = []
        self._plans: dict[str, np.ndarray] = {}
        self._active: Policy | None = None
        self._key: Any = None
        self._twins: tuple[Twin, Twin] | None = None
        self._basis = np.zeros((0, 0))

    def _bind_twins(self, env: Any) -> tuple[Twin, Twin]:
        """The exact twin of the env's settings and controller model, and its 50 ms-tick copy."""
        key = (env.settings, env.controller_model.tobytes())
        if key != self._key:
            twin = Twin.from_env(env)
            self._key, self._twins = key, (twin, twin.with_tick(RANKING_DT))
            if self.heads is not None:
                self._basis = agent_step_basis(self.heads.n_coef, twin.settings)
        return self._twins

    def check(self, env: Any) -> dict[str, float]:
        """Each exactly scored candidate's twin torque [N·m·s] (+inf if unsuccessful) from the env's
        current state; the profiles of the ones that are plans go to ``self._plans``."""
        twin, coarse = self._bind_twins(env)
        state, task = twin.state_from_env(env)
        if self.actor is not None:
            network, _ = self.actor.rollout(twin, task, state.copy())
        else:  # a path-mode network: batched torch calls, one per agent step
            from policies.twin_rollout import policy_rollout

            network = policy_rollout(self.network.model.policy, self.network.spec, self.network.twin_normalizer(),
                                     twin, task, state.copy())
        rns = self.fallbacks["rns"]
        plans = {"pinv": np.zeros(twin.n_steps),
                 "rns": rns.twin_speeds(twin, task, state)[0]}
        if self.heads is not None:  # the plans ranked on the 50 ms twin, the best exact_heads kept
            coefficients = self.heads.coefficients(task["q_start"], task["delta"])[0]  # [K × n_coef]
            profiles = np.vstack([plans["pinv"], plans["rns"], coefficients @ self._basis.T])
            ranked = coarse.rollout(np.repeat(task, len(profiles)), profiles, np.repeat(state, len(profiles)))
            order = np.argsort(np.where(ranked.success, ranked.torque, np.inf), kind="stable")[:self.exact_heads]
            names = [CANDIDATES[1 + i] if i < 2 else f"head{i - 2}" for i in order]
            plans = {name: profiles[i] for name, i in zip(names, order)}
        names = list(plans)
        exact = twin.rollout(np.repeat(task, len(names)), np.stack([plans[n] for n in names]),
                             np.repeat(state, len(names)))
        self._plans = plans
        torque = {"network": float(network.torque[0]) if network.success[0] else float("inf")}
        torque.update({n: float(t) if ok else float("inf") for n, t, ok in zip(names, exact.torque, exact.success)})
        return torque

    def reset(self, env: gym.Env) -> None:
        super().reset(env)
        base = unwrap(env)
        if base.step_count != 0:
            raise RuntimeError("ppo-checked checks at the episode's start; reset the env first")
        started = time.perf_counter()
        self.twin_torque = self.check(base)
        best = min(self.twin_torque, key=lambda name: self.twin_torque[name])  # dict order breaks ties
        self.choice = best if np.isfinite(self.twin_torque[best]) else "pinv"
        if self.choice == "network":
            self._active = self.network
        elif self.choice in self.fallbacks:
            self._active = self.fallbacks[self.choice]
        else:
            self._active = NullProfilePolicy(self._plans[self.choice])
        self._active.reset(env)
        self.decision_seconds.append(time.perf_counter() - started)

    def _action(self, observation: np.ndarray) -> np.ndarray:
        if self._active is None:
            raise RuntimeError(f"{self.name}: call reset(env) before predict()")
        return self._active._action(observation)

    def __getstate__(self) -> dict[str, Any]:
        state = super().__getstate__()
        state.update(_key=None, _twins=None, _basis=np.zeros((0, 0)))  # rebuilt in the worker
        return state
