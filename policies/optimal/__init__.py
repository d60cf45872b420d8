"""The off-line optimal null-space profile (the stand-in for the paper's SCGRA, §4.2), by job:

* :mod:`~policies.optimal.basis`: the B-spline profile family (whole episodes and the rest of one);
* :mod:`~policies.optimal.lbfgs`: a batched L-BFGS, one line search per row;
* :mod:`~policies.optimal.config`: the solver's settings;
* :mod:`~policies.optimal.solver`: the multi-start solver on the twin;
* :mod:`~policies.optimal.cache`: MuJoCo replays, task keys and the JSON caches;
* :mod:`~policies.optimal.policy`: the cached optimum as a policy (``optimal``).

Names load from their modules on first use, so ``policies.optimal.config`` imports without the twin.
"""

import importlib
from typing import Any

_MODULES = {
    "basis": ("agent_step_basis", "horizon_basis", "spline_basis"),
    "cache": ("DEFAULT_CACHE", "PLANS", "CachedProfile", "load_cache", "measure", "replay", "store_results", "task_key",
              "task_key_for", "user_cache_path"),
    "config": ("RESTART_KINDS", "SolverConfig"),
    "lbfgs": ("BatchedLBFGS",),
    "policy": ("NullProfilePolicy", "OptimalControl"),
    "solver": ("ProfileSolver", "Solution", "objective_weights"),
}
_LAZY = {name: f"policies.optimal.{module}" for module, names in _MODULES.items() for name in names}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'policies.optimal' has no attribute {name!r}")


__all__ = sorted(_LAZY)
