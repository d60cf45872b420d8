"""The torque-limit board: the scoreboard's policies under a joint torque limit (``torque_limit``), in MuJoCo.

``python -m evaluate.torque_limits`` runs every policy of :data:`POLICIES` on the reference task and the
random tasks of ``--seeds`` in one env per limit of ``--limits`` [N·m] (``inf``: none, the default env),
through the scoreboard (``evaluate.scoreboard.run_board``, one env variant per limit), and writes
``board.json``/``board.csv``/``board.txt`` and ``torque_limits.png`` (torque and successes against the limit)
to ``--out``. Per limit and policy: successes, the median ∫Σ|τᵢ|dt of the successful episodes [N·m·s], the
median per-task ratio to pinv at the same limit (``envs.metrics``' default rule: tasks both solve), the worst
hand error [mm] and the largest |τᵢ| of any tick [N·m], all MuJoCo's (``data.actuator_force``).

Why 50, 30 and 20 N·m: pinv, the norm-minimizing baseline, peaks at 2.0–47.3 N·m per tick over the reference
task and seeds 1000–1099 (median 13.5; 25.0 on the reference task; 27 of the 101 above 20 N·m, 12 above 30,
none above 50: the ``inf`` rows of ``results/torque_limits``), while the best profiles (optimal, ppo, mpc) open
with impulses of a few hundred N·m. 50 N·m leaves pinv free and cuts only those impulses; 30 N·m sits among
pinv's larger peaks and 20 N·m inside its range.

``optimal`` replays the cached profile of the MJCF's robot, solved without a limit (``plan="nominal"``): under
a limit its replay saturates, and the board reports it as measured (nothing is re-solved). ``limit`` replays,
in the env's ``torque`` mode, the OCP solved under the same limit (the limit cache's ``tube@L``), and every
policy's ratio to it is the last column.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from typing import Any, Sequence

import numpy as np

from envs import metrics
from envs.cli import DefaultsFormatter, OneLineParser, check_workers_and_out, parse_args, refuse, single_threaded
from envs.seeds import SCOREBOARD_SEEDS, parse_evaluation_seeds

PROG = "python -m evaluate.torque_limits"
POLICIES = ("pinv", "dme", "rns", "optimal", "ppo", "ppo-checked", "mpc", "limit")
#: Policies ``--policies`` also accepts, outside the default board (``mpc-path`` acts in ``action_mode="path"``).
EXTRA_POLICIES = ("mpc-path",)
DEFAULT_LIMITS = (math.inf, 50.0, 30.0, 20.0)
BASELINE = "pinv"
LIMIT = "limit"
DEFINITIONS = {"torque_median": "median ∫Σ|τᵢ|dt [N·m·s] over the successful episodes, MuJoCo",
               "ratio_to_pinv": "median over the tasks both solve of τ/τ_pinv at the same limit (envs.metrics)",
               "ratio_to_limit": "median over the tasks both solve of τ/τ_limit, the OCP's limit at the same "
                                 "torque limit (policies.limit: tube@L)",
               "worst_hand_error_mm": "max over episodes of the largest tracking error [mm] (diverged: none)",
               "peak_torque": "max over episodes of the largest |τᵢ| of any control tick [N·m]",
               "saturated_fraction_median": "median over episodes of the fraction of ticks with a joint at the limit"}


def variant_name(limit: float) -> str:
    """The board's name of the env at ``limit`` [N·m]: ``"20N·m"``, ``"inf"``."""
    return "inf" if math.isinf(limit) else f"{limit:g}N·m"


def variants(limits: Sequence[float]) -> dict[str, dict[str, Any]]:
    """{name: env kwargs} of every limit (``inf`` too, so that its rows carry the peak torque)."""
    return {variant_name(limit): {"torque_limit": float(limit)} for limit in limits}


def entries(labels: Sequence[str]) -> list[Any]:
    """The scoreboard entries; ``optimal`` the MJCF robot's cached optimum, solved without a limit."""
    from evaluate.scoreboard import PolicyEntry

    return [PolicyEntry("optimal", label, {"plan": "nominal", "solve_missing": False}) if label == "optimal"
            else PolicyEntry(label, label) for label in labels]


def _limits(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ValueError(f"--limits must be comma-separated numbers of N·m (inf: none), got {text!r}") from None
    if not values or any(math.isnan(v) or v <= 0 for v in values):
        raise ValueError(f"--limits must be positive numbers of N·m (inf: none), got {text!r}")
    return sorted(dict.fromkeys(values), reverse=True)


# --------------------------------------------------------------------- aggregates
def aggregate(rows: Sequence[dict[str, Any]], labels: Sequence[str], limits: Sequence[float]) -> list[dict[str, Any]]:
    """One row per (limit, policy): episodes, skipped, successes, torque_median, ratio_to_pinv, paired_tasks,
    worst_hand_error_mm, peak_torque, saturated_fraction_median (None where undefined)."""
    table = []
    for limit in limits:
        name = variant_name(limit)
        mine_rows = [r for r in rows if r.get("variant") == name]
        tasks = sorted({(r["task"], r["seed"]) for r in mine_rows}, key=str)
        solved = {label: {(r["task"], r["seed"]): r["episode_torque"] for r in mine_rows
                          if r["policy"] == label and r["status"] == "ok" and r["success"]} for label in labels}
        for label in labels:
            mine = [r for r in mine_rows if r["policy"] == label]
            ran = [r for r in mine if r["status"] == "ok"]
            torque = [r["episode_torque"] for r in ran if r["success"]]
            errors = [r["max_hand_error"] for r in ran if r["max_hand_error"] is not None]
            peaks = [r["episode_peak_torque"] for r in ran if r.get("episode_peak_torque") is not None]
            saturated = [r["saturated_fraction"] for r in ran if r.get("saturated_fraction") is not None]
            ratios = metrics.paired_ratios(metrics.torque_array(solved[label], tasks),
                                           metrics.torque_array(solved.get(BASELINE, {}), tasks))
            to_limit = metrics.paired_ratios(metrics.torque_array(solved[label], tasks),
                                             metrics.torque_array(solved.get(LIMIT, {}), tasks))
            table.append({"limit": limit if math.isfinite(limit) else None, "variant": name, "policy": label,
                          "episodes": len(ran), "skipped": len(mine) - len(ran), "successes": len(torque),
                          "torque_median": metrics.median(torque), "ratio_to_pinv": metrics.median(ratios),
                          "paired_tasks": len(ratios), "ratio_to_limit": metrics.median(to_limit),
                          "worst_hand_error_mm": 1e3 * max(errors) if errors else None,
                          "peak_torque": max(peaks) if peaks else None,
                          "peak_torque_min": min(peaks) if peaks else None,
                          "saturated_fraction_median": metrics.median(saturated)})
    return table


def format_board(table: Sequence[dict[str, Any]], n_tasks: int, seeds: Sequence[int]) -> str:
    """The board as text."""
    def cell(value: Any, fmt: str) -> str:
        return "—" if value is None else format(value, fmt)

    seed_text = f"seeds {seeds[0]}–{seeds[-1]}" if seeds else "no seeds"
    lines = [f"Torque-limit board: {n_tasks} tasks (the reference task and {seed_text}); MuJoCo, "
             "torque ∫Σ|τᵢ|dt [N·m·s] of successful episodes",
             "ratio = median over tasks both solve of τ/τ_pinv (τ/τ_limit) at the same limit; peak = largest |τᵢ| "
             "of any tick;", "optimal replays the unlimited optimum; limit replays the OCP solved at that torque "
             "limit (tube@L), open loop in torque mode", "",
             f"{'limit':>8} {'policy':<12} {'success':>8} {'torque med':>11} {'ratio':>7} {'ratio':>7} "
             f"{'worst err':>10} {'peak |τ|':>9} {'sat. ticks':>10}",
             f"{'[N·m]':>8} {'':<12} {'':>8} {'[N·m·s]':>11} {'/pinv':>7} {'/limit':>7} {'[mm]':>10} {'[N·m]':>9} "
             f"{'median':>10}"]
    for r in table:
        limit = "inf" if r["limit"] is None else f"{r['limit']:g}"
        skipped = f" ({r['skipped']} skipped)" if r["skipped"] else ""
        lines.append(f"{limit:>8} {r['policy']:<12} {r['successes']:>4}/{r['episodes']:<3} "
                     f"{cell(r['torque_median'], '.1f'):>11} {cell(r['ratio_to_pinv'], '.3f'):>7} "
                     f"{cell(r.get('ratio_to_limit'), '.3f'):>7} "
                     f"{cell(r['worst_hand_error_mm'], '.1f'):>10} {cell(r['peak_torque'], '.1f'):>9} "
                     f"{cell(r['saturated_fraction_median'], '.3f'):>10}{skipped}")
    return "\n".join(lines)


def draw(table: Sequence[dict[str, Any]], labels: Sequence[str], path: str) -> None:
    """Median torque and successes against the limit, one colour per policy (∞ drawn at the right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    limits = sorted({r["limit"] for r in table if r["limit"] is not None})
    spot = {lim: i for i, lim in enumerate(limits)}
    spot[None] = len(limits)
    fig, (ax_t, ax_s) = plt.subplots(1, 2, figsize=(11, 4.2))
    for i, label in enumerate(labels):
        mine = sorted((r for r in table if r["policy"] == label), key=lambda r: spot[r["limit"]])
        x = [spot[r["limit"]] for r in mine]
        colour = f"C{i}"
        ax_t.plot(x, [np.nan if r["torque_median"] is None else r["torque_median"] for r in mine], "o-",
                  color=colour, label=label)
        ax_s.plot(x, [r["successes"] for r in mine], "o-", color=colour, label=label)
    ticks = [f"{lim:g}" for lim in limits] + ["∞"]
    for ax, ylabel in ((ax_t, "median ∫Σ|τᵢ|dt, successful [N·m·s]"), (ax_s, "successful episodes")):
        ax.set_xticks(range(len(ticks)), ticks)
        ax.set_xlabel("torque limit [N·m]")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    ax_t.set_yscale("log")
    ax_s.legend(fontsize=8)
    fig.suptitle("Policies under a joint torque limit (MuJoCo)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_outputs(out: str, meta: dict[str, Any], rows: list[dict[str, Any]]) -> list[str]:
    """Aggregate ``rows``, write the board's files to ``out`` and print its text; the files' names."""
    from evaluate import scoreboard
    from evaluate.rollout import LIMIT_KEYS

    limits = [math.inf if v is None else float(v) for v in meta["limits"]]
    table = aggregate(rows, meta["policies"], limits)
    text = format_board(table, 1 + len(meta["seeds"]), meta["seeds"])
    print(text)
    with open(os.path.join(out, "board.json"), "w") as f:
        json.dump({"metadata": {**meta, "definitions": DEFINITIONS}, "table": table, "episodes": rows}, f,
                  indent=1, allow_nan=False)
        f.write("\n")
    scoreboard.write_csv(os.path.join(out, "board.csv"), rows, ("variant",) + scoreboard.CSV_COLUMNS
                         + tuple(k for k in LIMIT_KEYS if k not in scoreboard.CSV_COLUMNS))
    with open(os.path.join(out, "board.txt"), "w") as f:
        f.write(text + "\n")
    draw(table, meta["policies"], os.path.join(out, "torque_limits.png"))
    return ["board.json", "board.csv", "board.txt", "torque_limits.png"]


# ------------------------------------------------------------------- command line
def build_parser() -> OneLineParser:
    parser = OneLineParser(prog=PROG, description=__doc__.split("\n\n")[0], formatter_class=DefaultsFormatter)
    parser.add_argument("--limits", default=",".join("inf" if math.isinf(v) else f"{v:g}" for v in DEFAULT_LIMITS),
                        help="torque limits [N·m], comma separated (inf: none)")
    parser.add_argument("--seeds", default=f"{SCOREBOARD_SEEDS.start}-{SCOREBOARD_SEEDS.stop - 1}",
                        help="random-task seeds (evaluation seeds 1000–9999), besides the reference task")
    parser.add_argument("--policies", default=",".join(POLICIES), help="scoreboard policies, comma separated")
    parser.add_argument("--workers", type=int, default=2, help="worker processes")
    parser.add_argument("--out", default="results/torque_limits", help="output folder")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--aggregate-only", action="store_true",
                        help="rewrite the tables and figure from --out's board.json, running nothing")
    return parser


def aggregate_only(out: str) -> int:
    """Rewrite the board's table, text and figure from ``out``/board.json (no episodes run)."""
    try:
        with open(os.path.join(out, "board.json")) as f:
            board = json.load(f)
        meta, rows = board["metadata"], board["episodes"]
    except (OSError, ValueError, KeyError) as err:
        return refuse(PROG, f"--aggregate-only needs a board.json in --out {out!r}: {err}")
    meta.pop("definitions", None)
    written = write_outputs(out, meta, rows)
    print(f"\nrewrote {', '.join(written)} in {out} from its episodes")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    single_threaded()
    args = parse_args(build_parser(), argv)
    if isinstance(args, int):
        return args
    if args.aggregate_only:
        return aggregate_only(args.out)
    try:
        limits = _limits(args.limits)
        seeds = parse_evaluation_seeds(args.seeds)
        labels = list(dict.fromkeys(v.strip() for v in args.policies.split(",") if v.strip()))
        unknown = [v for v in labels if v not in POLICIES + EXTRA_POLICIES]
        if not labels or unknown:
            raise ValueError(f"--policies: unknown {', '.join(map(repr, unknown)) or 'empty list'}; choose from "
                             f"{', '.join(POLICIES)}")
        check_workers_and_out(args.workers, args.out)
    except ValueError as err:
        return refuse(PROG, str(err))
    if BASELINE not in labels:
        labels.insert(0, BASELINE)  # the ratios' baseline
    from evaluate import scoreboard

    started = time.perf_counter()
    rows = scoreboard.evaluate(entries(labels), {"reference": [None], "random": list(seeds)}, workers=args.workers,
                               progress=not args.quiet, variants=variants(limits))
    decision_ms = scoreboard.decision_times(rows)
    meta = {"seeds": list(seeds), "limits": [v if math.isfinite(v) else None for v in limits], "policies": labels,
            "variants": {k: {"torque_limit": v["torque_limit"] if math.isfinite(v["torque_limit"]) else None}
                         for k, v in variants(limits).items()}}
    written = write_outputs(args.out, meta, rows)
    with open(os.path.join(args.out, "run_metadata.json"), "w") as f:
        json.dump({"argv": list(sys.argv[1:] if argv is None else argv), "workers": args.workers,
                   "decision_ms": decision_ms, "total_seconds": round(time.perf_counter() - started, 1)}, f, indent=1)
        f.write("\n")
    print(f"\nwrote {', '.join(written)} and run_metadata.json to {args.out} ({time.perf_counter() - started:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
