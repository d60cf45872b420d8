"""The limit OCP's options (:class:`LimitConfig`), apart from the OCP so that reading them needs no CasADi."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from typing import Any

#: Policies whose MuJoCo trajectory can warm-start the OCP (``policies.make_policy`` names).
WARM_STARTS = ("pinv", "optimal")
#: IPOPT's return statuses taken as converged.
CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


@dataclass(frozen=True)
class LimitConfig:
    """The limit OCP's options.

    Attributes:
        tube: m, the hand's allowed distance from the reference (0: exact tracking at the nodes).
        final: m, the allowed final distance from the target.
        torque_limit: N·m, |τᵢ| bound per joint (inf: none).
        n_intervals: N, shooting intervals (one torque each; must divide the episode's agent steps).
        substeps: RK4 substeps per interval.
        warm_starts: policies whose MuJoCo trajectories start IPOPT (:data:`WARM_STARTS`).
        tol, max_iter, print_level: IPOPT's ``tol``, ``max_iter``, ``print_level``.
        mu_init, bound_push: IPOPT's initial barrier parameter and its ``bound_push``/``bound_frac``: small,
            so that the barrier keeps the warm start (at IPOPT's defaults, 0.1 and 0.01, the solve from the
            cache's trajectory of the reference task ends in a failed restoration).
        ipopt: further IPOPT options (name → value), e.g. ``(("mu_strategy", "adaptive"),)``.
    """

    tube: float = 0.0
    final: float = 0.009
    torque_limit: float = math.inf
    n_intervals: int = 100
    substeps: int = 1
    warm_starts: tuple[str, ...] = WARM_STARTS
    tol: float = 1e-8
    max_iter: int = 3000
    print_level: int = 0
    mu_init: float = 1e-4
    bound_push: float = 1e-6
    ipopt: tuple[tuple[str, Any], ...] = field(default=())

    def __post_init__(self) -> None:
        checks = (
            (isinstance(self.tube, (int, float)) and math.isfinite(self.tube) and self.tube >= 0,
             f"tube must be a finite distance ≥ 0 m, got {self.tube!r}"),
            (isinstance(self.final, (int, float)) and math.isfinite(self.final) and self.final > 0,
             f"final must be a finite distance > 0 m, got {self.final!r}"),
            (isinstance(self.torque_limit, (int, float)) and not math.isnan(self.torque_limit)
             and self.torque_limit > 0, f"torque_limit must be > 0 N·m (inf: none), got {self.torque_limit!r}"),
            (isinstance(self.n_intervals, int) and self.n_intervals >= 1,
             f"n_intervals must be an integer ≥ 1, got {self.n_intervals!r}"),
            (isinstance(self.substeps, int) and self.substeps >= 1,
             f"substeps must be an integer ≥ 1, got {self.substeps!r}"),
            (len(self.warm_starts) > 0 and all(w in WARM_STARTS for w in self.warm_starts),
             f"warm_starts must be a non-empty subset of {WARM_STARTS}, got {self.warm_starts!r}"),
            (isinstance(self.tol, (int, float)) and self.tol > 0, f"tol must be > 0, got {self.tol!r}"),
            (isinstance(self.mu_init, (int, float)) and self.mu_init > 0, f"mu_init must be > 0, got {self.mu_init!r}"),
            (isinstance(self.bound_push, (int, float)) and 0 < self.bound_push < 0.5,
             f"bound_push must be in (0, 0.5), got {self.bound_push!r}"),
            (isinstance(self.max_iter, int) and self.max_iter >= 1, f"max_iter must be ≥ 1, got {self.max_iter!r}"),
        )
        for ok, message in checks:
            if not ok:
                raise ValueError(message)

    def ipopt_options(self) -> dict[str, Any]:
        return {"tol": self.tol, "max_iter": self.max_iter, "print_level": self.print_level, "sb": "yes",
                "mu_init": self.mu_init, "bound_push": self.bound_push, "bound_frac": self.bound_push,
                **dict(self.ipopt)}


def config_dict(config: LimitConfig) -> dict[str, Any]:
    """The options as JSON values (inf as the string "inf", tuples as lists): equal to themselves read back."""
    out = asdict(config)
    out["torque_limit"] = "inf" if math.isinf(config.torque_limit) else config.torque_limit
    return json.loads(json.dumps(out))
