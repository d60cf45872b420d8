"""The robustness board's envs (payload × controller model), policies and names."""

from __future__ import annotations

from typing import Any, Sequence

PROG = "python -m evaluate.robustness"
DEFAULT_PAYLOADS = (0.0, 25.0, 50.0, 100.0, 200.0)
#: The board's policies (:func:`entries`).
POLICIES = ("pinv", "dme", "rns", "optimal", "optimal-plant", "ppo", "mpc")
#: Policies ``--policies`` also accepts, outside the default board (``mpc-path`` acts in ``action_mode="path"``).
EXTRA_POLICIES = ("mpc-path",)
#: optimal-plant's cache, in --out.
PLANT_CACHE = "optimal_plant_cache.json"
DEFAULT_NOISE = 0.01
#: Times [s] at which the estimator's error is reported.
ESTIMATE_TIMES = (0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0)
BASELINE = "pinv"
#: What board.json's numbers are.
DEFINITIONS = {"episode_torque": "∫Σ|τᵢ|dt [N·m·s], MuJoCo, successful episodes only",
               "worst_hand_error_mm": "max over episodes of the largest tracking error [mm]",
               "worst_feasible_hand_error_mm": "the same over the tasks some policy solves with the exact model",
               "infeasible": "tasks no policy solves with the exact model",
               "estimator": "|m̂/m − 1| [%] after t s of pinv's motion, over the tasks"}


def variant_name(payload: float, model: str) -> str:
    """The board's name of an env: ``"100kg/estimated"``."""
    return f"{payload:g}kg/{model}"


def variants(payloads: Sequence[float], models: Sequence[str], noise: float) -> dict[str, dict[str, Any]]:
    """{name: env kwargs} of every payload × controller model (the estimator measuring with ``noise``);
    at 0 kg no ``nominal`` (it is the plant's model: see :func:`with_zero_nominal`)."""
    out = {}
    for payload in payloads:
        for model in models:
            if payload == 0.0 and model == "nominal":
                continue
            kwargs: dict[str, Any] = {"payload_mass": float(payload), "controller_model": model}
            if model == "estimated":
                kwargs["velocity_noise"] = float(noise)
            out[variant_name(payload, model)] = kwargs
    return out


def with_zero_nominal(rows: list[dict[str, Any]], models: Sequence[str]) -> list[dict[str, Any]]:
    """``rows`` with the 0 kg exact model's episodes also as the 0 kg nominal model's (the same env)."""
    if "nominal" not in models or "exact" not in models:
        return rows
    exact, nominal = variant_name(0.0, "exact"), variant_name(0.0, "nominal")
    return rows + [{**row, "variant": nominal} for row in rows if row.get("variant") == exact]


def entries(policies: Sequence[str], plant_cache: str) -> list[Any]:
    """The scoreboard entries of ``policies`` (labels as :data:`POLICIES`)."""
    from evaluate.scoreboard import PolicyEntry

    out = []
    for label in policies:
        if label == "optimal":  # the MJCF robot's optimum, whatever the plant carries
            out.append(PolicyEntry("optimal", label, {"plan": "nominal", "solve_missing": False}))
        elif label == "optimal-plant":
            out.append(PolicyEntry(f"optimal:{plant_cache}", label, {"plan": "plant", "solve_missing": False}))
        else:
            out.append(PolicyEntry(label, label))
    return out
