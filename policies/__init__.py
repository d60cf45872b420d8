"""Policies for ``SpaceManipulator-v0``, all behind one SB3-style ``predict`` interface.

``make_policy(spec)`` builds one from a name (``policies.registry.POLICIES``):

| spec            | policy                                                        |
|-----------------|---------------------------------------------------------------|
| `pinv`          | :class:`PseudoInverse`: zero null-space action                |
| `dme`           | :class:`DMEExpert`: the paper's DME task-priority law         |
| `dme-hold`      | :class:`DMEHold`: eq. 22's compensation term alone (φ̇_id = 0) |
| `dme-gradient`  | :class:`DMEGradient`: gradient projection on dᵀGd             |
| `rns`           | :class:`ReactionNullSpace`: null motion that stops base rotation |
| `optimal[:CACHE]` | :class:`OptimalControl`: cached off-line optimum per task (default cache: shipped) |
| `ppo[:PATH]`    | :class:`LearnedPolicy`: a trained model (default: shipped)    |
| `ppo-checked[:PATH]` | :class:`CheckedNetwork`: the model, checked on the twin against pinv and rns at the start |
| `ppo-scratch`   | :class:`LearnedPolicy`: the shipped agent of RL alone, from scratch (no imitation) |
| `ppo-path`      | :class:`LearnedPolicy`: the shipped agent of ``action_mode="path"`` (cloned from its optima, DAgger) |
| `ppo-path-checked` | :class:`CheckedNetwork`: ``ppo-path``, checked on the twin against pinv and rns at the start |
| `mpc[:K=V,...]` | :class:`MPC`: receding-horizon control on the twin (options: ``MPCConfig``) |
| `mpc-path[:K=V,...]` | :class:`MPCPath`: ``mpc`` in ``action_mode="path"``, planning the reference's correction too |
| `limit[:PROBLEM]` | :class:`LimitPolicy`: the task's physical limit (OCP torques), in ``action_mode="torque"`` |

The classes load on first use (``from policies import DMEExpert`` imports MuJoCo and the kernel;
``import policies`` alone does not).
"""

from __future__ import annotations

import importlib
import os
from typing import TYPE_CHECKING, Any

from policies.registry import POLICY_NAMES, check_spec

if TYPE_CHECKING:
    from policies.base import Policy

#: Public name → its module (loaded on first use).
_LAZY = {"Policy": "policies.base", "unwrap": "policies.base", "DEFAULT_MODEL_DIR": "policies.learned", "DMEExpert": "policies.dme_expert",
         "DMEGradient": "policies.dme_expert", "DMEHold": "policies.dme_expert", "LearnedPolicy": "policies.learned",
         "ModelLoadError": "policies.learned", "OptimalControl": "policies.optimal",
         "PseudoInverse": "policies.pinv", "ReactionNullSpace": "policies.reaction_null_space",
         "CheckedNetwork": "policies.checked", "MPC": "policies.mpc", "MPCPath": "policies.mpc",
         "LimitPolicy": "policies.limit.policy"}
#: Policy name → (module, class) of the policies that take no options.
_PLAIN = {"pinv": ("policies.pinv", "PseudoInverse"), "dme": ("policies.dme_expert", "DMEExpert"),
          "dme-hold": ("policies.dme_expert", "DMEHold"), "dme-gradient": ("policies.dme_expert", "DMEGradient"),
          "rns": ("policies.reaction_null_space", "ReactionNullSpace"), "optimal": ("policies.optimal", "OptimalControl")}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'policies' has no attribute {name!r}")


def make_policy(spec: str, **kwargs: Any) -> "Policy":
    """Build a policy from ``spec`` (see the module table); kwargs go to its constructor.

    Raises:
        ValueError: for an unknown name or bad options.
        FileNotFoundError / ModelLoadError: for a missing or corrupt model path.
    """
    name, path = check_spec(spec)
    if name == "ppo":
        from policies.learned import DEFAULT_MODEL_DIR, LearnedPolicy

        return LearnedPolicy(path or DEFAULT_MODEL_DIR, **kwargs)
    if name == "ppo-checked":
        from policies.checked import CheckedNetwork
        from policies.learned import DEFAULT_MODEL_DIR

        return CheckedNetwork(path or DEFAULT_MODEL_DIR, **kwargs)
    if name == "ppo-scratch":
        from policies.learned import LearnedPolicy
        from policies.registry import SCRATCH_MODEL_DIR

        return LearnedPolicy(SCRATCH_MODEL_DIR, **kwargs)
    if name in ("ppo-path", "ppo-path-checked"):
        from policies.registry import PATH_MODEL_DIR

        if name == "ppo-path":
            from policies.learned import LearnedPolicy

            return LearnedPolicy(PATH_MODEL_DIR, **kwargs)
        from policies.checked import CheckedNetwork

        return CheckedNetwork(PATH_MODEL_DIR, **kwargs)
    if name in ("mpc", "mpc-path"):
        from policies.mpc import MPC, MPCConfig, MPCPath

        cls = MPC if name == "mpc" else MPCPath
        return cls(MPCConfig.parse(path, base=getattr(cls, "DEFAULTS", None)), **kwargs)
    if name == "limit":
        from policies.limit.policy import LimitPolicy

        return LimitPolicy(problem=path or None, **kwargs)
    module, cls = _PLAIN[name]
    policy_class = getattr(importlib.import_module(module), cls)
    if name == "optimal" and path:
        if not os.path.isfile(os.path.expanduser(path)):
            raise FileNotFoundError(f"optimal-control cache not found: {path}")
        return policy_class(cache_path=os.path.expanduser(path), **kwargs)
    return policy_class(**kwargs)


__all__ = ["POLICY_NAMES", "DMEExpert", "DMEGradient", "DMEHold", "CheckedNetwork", "LearnedPolicy", "MPC",
           "LimitPolicy", "MPCPath", "ModelLoadError", "OptimalControl", "Policy", "PseudoInverse", "ReactionNullSpace", "make_policy",
           "unwrap"]
