"""The robustness board as text (``board.txt``, what the command prints)."""

from __future__ import annotations

from typing import Any, Sequence

from evaluate.robustness.settings import ESTIMATE_TIMES

def _cell(row: dict[str, Any] | None) -> str:
    if row is None:
        return "–"
    torque = "–" if row["torque_median"] is None else f"{row['torque_median']:.1f}"
    worst = "–" if row["worst_feasible_hand_error_mm"] is None else f"{row['worst_feasible_hand_error_mm']:.1f}"
    return f"{row['successes']:>3d}/{row['episodes']:<3d} {torque:>6s} {worst:>6s}"


def format_board(table: list[dict[str, Any]], comps: dict[str, Any], estimator: list[dict[str, Any]],
                 models: Sequence[str], seeds: Sequence[int], noise: float) -> str:
    """The board as text: the table, the comparisons and the estimator's errors."""
    index = {(r["policy"], r["payload_mass"], r["controller_model"]): r for r in table}
    labels = list(dict.fromkeys(r["policy"] for r in table))
    payloads = list(dict.fromkeys(r["payload_mass"] for r in table))
    span = f"{min(seeds)}–{max(seeds)}" if seeds else "none"
    lines = [f"Robustness board: a payload at the hand, {len(seeds)} tasks (seeds {span}); MuJoCo torque "
             f"∫Σ|τ|dt [N·m·s], successful episodes only", "",
             "each cell: successes/episodes, median torque [N·m·s], worst hand error [mm] on the feasible tasks "
             f"(those some policy solves with the exact model); estimated: velocity noise {noise:g}",
             f"{'policy':14s} {'payload':>7s}  " + "  ".join(f"{m:^24s}" for m in models)]
    for label in labels:
        for payload in payloads:
            cells = [_cell(index.get((label, payload, m))) for m in models]
            lines.append(f"{label:14s} {payload:>5g}kg  " + "  ".join(f"{c:^24s}" for c in cells))
    lines += ["", "comparisons (median per-task ratio on tasks both solve, n tasks; ratios of medians to pinv):"]
    for payload, entry in comps.items():
        parts = []
        for key in ("mpc_estimated_to_known", "mpc-path_estimated_to_known", "mpc_estimated_to_plant_optimum",
                    "mpc_estimated_to_stale_optimum"):
            if key in entry and entry[key][0] is not None:
                parts.append(f"{key} {entry[key][0]:.4f} (n={entry[key][1]})")
        for key in ("stale_optimum_to_pinv", "mpc_estimated_to_pinv"):
            if entry.get(key) is not None:
                parts.append(f"{key} {entry[key]:.3f}")
        if "infeasible" in entry:
            parts.append(f"infeasible with the exact model {len(entry['infeasible'])} {entry['infeasible']}; "
                         f"pinv exact failures {len(entry['pinv_exact_failures'])}")
        lines.append(f"  {payload} kg: " + "; ".join(parts))
    if estimator:
        lines += ["", "payload estimate |m̂/m − 1| [%] under pinv's motion, median / max over tasks:"]
        lines.append(f"  {'payload':>7s} {'noise':>6s}  " + "  ".join(f"{t:>13g}s" for t in ESTIMATE_TIMES))
        for row in estimator:
            cells = [f"{row[f'{t:g}s']['median']:.2g}/{row[f'{t:g}s']['max']:.2g}" for t in ESTIMATE_TIMES]
            lines.append(f"  {row['payload_mass']:>5g}kg {row['velocity_noise']:>6g}  "
                         + "  ".join(f"{c:>14s}" for c in cells))
    return "\n".join(lines)
