"""The robustness board's table and comparisons from its episodes' rows (ratios: ``envs.metrics``)."""

from __future__ import annotations

from typing import Any, Sequence

from envs import metrics
from envs.settings import CONTROLLER_MODELS
from evaluate.robustness.settings import BASELINE, variant_name


def _torques(rows: list[dict[str, Any]], variant: str, label: str) -> dict[int, float]:
    """{seed: episode torque} of the successful episodes of ``label`` in ``variant``."""
    return {r["seed"]: r["episode_torque"] for r in rows if r.get("variant") == variant and r["policy"] == label
            and r["status"] == "ok" and r["success"]}


def paired_ratio(rows: list[dict[str, Any]], a: tuple[str, str], b: tuple[str, str]) -> tuple[float | None, int]:
    """(median over the tasks both solve of τ_a/τ_b, how many) for (variant, label) pairs ``a`` and ``b``."""
    ratios = metrics.task_ratios(_torques(rows, *a), _torques(rows, *b))
    return metrics.median(ratios), len(ratios)


def infeasible_tasks(rows: list[dict[str, Any]], labels: Sequence[str], payloads: Sequence[float],
                     seeds: Sequence[int]) -> dict[float, list[int]]:
    """{payload: the tasks no policy solves with the exact model} (the payload made them infeasible for this
    controller: the loaded hand's line reaches the generalized Jacobian's singularity)."""
    return {payload: sorted(set(seeds) - {s for label in labels
                                          for s in _torques(rows, variant_name(payload, "exact"), label)})
            for payload in payloads}


def _worst_mm(episodes: list[dict[str, Any]]) -> float | None:
    """The largest tracking error [mm] over ``episodes`` (None if there are none)."""
    errors = [r["max_hand_error"] for r in episodes if r["max_hand_error"] is not None]
    return 1e3 * max(errors) if errors else None


def board_table(rows: list[dict[str, Any]], labels: Sequence[str], payloads: Sequence[float],
                models: Sequence[str], infeasible: dict[float, list[int]]) -> list[dict[str, Any]]:
    """One row per (policy, payload, model): episodes, successes, median torque [N·m·s], its median
    per-task ratio to ``pinv`` under the same model, the diverged episodes, and the worst hand error [mm]
    over every episode and over the feasible tasks (not in ``infeasible[payload]``)."""
    table = []
    for label in labels:
        for payload in payloads:
            for model in models:
                variant = variant_name(payload, model)
                mine = [r for r in rows if r.get("variant") == variant and r["policy"] == label and r["status"] == "ok"]
                if not mine:
                    continue
                torque = list(_torques(rows, variant, label).values())
                ratio, _ = paired_ratio(rows, (variant, label), (variant, BASELINE))
                excluded = set(infeasible.get(payload, ()))
                table.append({"policy": label, "payload_mass": payload, "controller_model": model,
                              "episodes": len(mine), "successes": int(sum(bool(r["success"]) for r in mine)),
                              "torque_median": metrics.median(torque),
                              "median_ratio_to_pinv": ratio, "diverged": int(sum(bool(r["diverged"]) for r in mine)),
                              "worst_hand_error_mm": _worst_mm(mine),
                              "worst_feasible_hand_error_mm": _worst_mm([r for r in mine if r["seed"] not in excluded])})
    return table


def comparisons(rows: list[dict[str, Any]], labels: Sequence[str], payloads: Sequence[float],
                models: Sequence[str], seeds: Sequence[int], infeasible: dict[float, list[int]]) -> dict[str, Any]:
    """The board's comparisons, per payload (where the board has the rows):

    * ``mpc_estimated_to_known``: median per-task τ(mpc, estimated)/τ(mpc, exact) (``mpc-path_estimated_to_known``
      the same of mpc-path);
    * ``mpc_estimated_to_plant_optimum``: median per-task τ(mpc, estimated)/τ(optimal-plant, exact);
    * ``mpc_estimated_to_stale_optimum``: median per-task τ(mpc, estimated)/τ(optimal, nominal), and the
      ratios of medians to pinv under the same model of both (``stale_optimum_to_pinv``,
      ``mpc_estimated_to_pinv``);
    * ``infeasible``: tasks no policy solves with the exact model (:func:`infeasible_tasks`);
      ``pinv_exact_failures``.
    """
    out: dict[str, Any] = {}
    for payload in payloads:
        v = {m: variant_name(payload, m) for m in CONTROLLER_MODELS}
        entry: dict[str, Any] = {}
        if {"exact", "estimated"} <= set(models) and "mpc-path" in labels:
            entry["mpc-path_estimated_to_known"] = paired_ratio(rows, (v["estimated"], "mpc-path"),
                                                                (v["exact"], "mpc-path"))
        if {"exact", "estimated"} <= set(models) and "mpc" in labels:
            entry["mpc_estimated_to_known"] = paired_ratio(rows, (v["estimated"], "mpc"), (v["exact"], "mpc"))
            if "optimal-plant" in labels:
                entry["mpc_estimated_to_plant_optimum"] = paired_ratio(rows, (v["estimated"], "mpc"),
                                                                       (v["exact"], "optimal-plant"))
        if {"nominal", "estimated"} <= set(models) and {"mpc", "optimal", BASELINE} <= set(labels):
            entry["mpc_estimated_to_stale_optimum"] = paired_ratio(rows, (v["estimated"], "mpc"),
                                                                   (v["nominal"], "optimal"))
            for key, (variant, label) in (("stale_optimum_to_pinv", (v["nominal"], "optimal")),
                                          ("mpc_estimated_to_pinv", (v["estimated"], "mpc"))):
                mine, base = _torques(rows, variant, label), _torques(rows, variant, BASELINE)
                tasks = sorted(set(mine) | set(base))
                entry[key] = metrics.ratio_of_medians(metrics.torque_array(mine, tasks),
                                                      metrics.torque_array(base, tasks), paired=True)
        if "exact" in models:
            entry["infeasible"] = infeasible[payload]
            entry["pinv_exact_failures"] = sorted(set(seeds) - set(_torques(rows, v["exact"], BASELINE)))
        out[f"{payload:g}"] = entry
    return out
