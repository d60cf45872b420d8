"""The off-line optimal null-space profile (the stand-in for the paper's SCGRA, §4.2), by job:

* :mod:`~policies.optimal.basis`: the B-spline profile family (whole episodes and the rest of one);
* :mod:`~policies.optimal.lbfgs`: a batched L-BFGS, one line search per row;
* :mod:`~policies.optimal.solver`: the multi-start solver on the twin;
* :mod:`~policies.optimal.cache`: MuJoCo replays, task keys and the JSON caches;
* :mod:`~policies.optimal.policy`: the cached optimum as a policy (``optimal``).
"""

from policies.optimal.basis import agent_step_basis, horizon_basis, spline_basis
from policies.optimal.cache import (
                                    DEFAULT_CACHE,
                                    PLANS,
                                    CachedProfile,
                                    load_cache,
                                    measure,
                                    replay,
                                    store_results,
                                    task_key,
                                    task_key_for,
                                    user_cache_path,
)
from policies.optimal.lbfgs import BatchedLBFGS
from policies.optimal.policy import NullProfilePolicy, OptimalControl
from policies.optimal.solver import (
                                    RESTART_KINDS,
                                    ProfileSolver,
                                    Solution,
                                    SolverConfig,
                                    objective_weights,
)

__all__ = ["DEFAULT_CACHE", "PLANS", "RESTART_KINDS", "BatchedLBFGS", "CachedProfile", "NullProfilePolicy", "OptimalControl",
           "ProfileSolver", "Solution", "SolverConfig", "agent_step_basis", "horizon_basis", "load_cache", "measure",
           "objective_weights", "replay", "spline_basis", "store_results", "task_key", "task_key_for",
           "user_cache_path"]
