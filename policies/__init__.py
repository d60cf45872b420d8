"""Policies for ``SpaceManipulator-v0``, all behind one SB3-style ``predict`` interface.

``make_policy(spec)`` builds one from a name:

| spec            | policy                                                        |
|-----------------|---------------------------------------------------------------|
| `pinv`          | :class:`PseudoInverse`: zero null-space action                |
| `dme`           | :class:`DMEExpert`: the paper's DME task-priority law         |
| `dme-hold`      | :class:`DMEHold`: eq. 22's compensation term alone (φ̇_id = 0) |
| `dme-gradient`  | :class:`DMEGradient`: gradient projection on dᵀGd             |
| `rns`           | :class:`ReactionNullSpace`: null motion that stops base rotation |
| `optimal[:CACHE]` | :class:`OptimalControl`: cached off-line optimum per task (default cache: shipped) |
| `ppo[:PATH]`    | :class:`LearnedPolicy`: a trained model (default: shipped)    |
| `ppo-scratch`   | :class:`LearnedPolicy`: the shipped agent of RL alone, from scratch (no imitation) |
| `mpc[:K=V,...]` | :class:`MPC`: receding-horizon control on the twin (options: ``MPCConfig``) |
"""

from __future__ import annotations

import os
from typing import Any

from policies.base import Policy, unwrap
from policies.dme_expert import DMEExpert, DMEGradient, DMEHold
from policies.learned import DEFAULT_MODEL_DIR, SCRATCH_MODEL_DIR, LearnedPolicy, ModelLoadError
from policies.optimal import OptimalControl
from policies.pinv import PseudoInverse
from policies.reaction_null_space import ReactionNullSpace

POLICY_NAMES = ("pinv", "dme", "dme-hold", "dme-gradient", "rns", "optimal", "ppo", "ppo-scratch", "mpc")


def make_policy(spec: str, **kwargs: Any) -> Policy:
    """Build a policy from ``spec`` (see the module table); kwargs go to its constructor.

    Raises:
        ValueError: for an unknown name.
        FileNotFoundError / ModelLoadError: for a missing or corrupt model path.
    """
    name, _, path = str(spec).partition(":")
    name = name.strip().lower()
    if name == "ppo":
        return LearnedPolicy(path or DEFAULT_MODEL_DIR, **kwargs)
    if name == "ppo-scratch" and not path:
        return LearnedPolicy(SCRATCH_MODEL_DIR, **kwargs)
    if name == "mpc":
        from policies.mpc import (  # the twin and the solver only when asked for
            MPC,
            MPCConfig,
        )

        return MPC(MPCConfig.parse(path), **kwargs)
    if name == "optimal" and path:
        if not os.path.isfile(os.path.expanduser(path)):
            raise FileNotFoundError(f"optimal-control cache not found: {path}")
        return OptimalControl(cache_path=os.path.expanduser(path), **kwargs)
    if path:
        raise ValueError(f"policy {name!r} takes no path (got {spec!r})")
    classes = {"pinv": PseudoInverse, "dme": DMEExpert, "dme-hold": DMEHold, "dme-gradient": DMEGradient,
               "rns": ReactionNullSpace, "optimal": OptimalControl}
    if name not in classes:
        raise ValueError(f"unknown policy {spec!r}; expected one of {', '.join(POLICY_NAMES)} (ppo as ppo[:PATH], optimal as optimal[:CACHE], mpc as mpc[:key=value,...])")
    return classes[name](**kwargs)


__all__ = ["POLICY_NAMES", "DMEExpert", "DMEGradient", "DMEHold", "LearnedPolicy", "ModelLoadError", "OptimalControl",
           "Policy", "PseudoInverse", "ReactionNullSpace", "make_policy", "unwrap"]
