"""``mpc``'s budget curve: its torque over the off-line optimum against its wall time per decision.

    python -m evaluate.mpc_budget                           # budgets 1, 3, 10, 30 ms; about 10 min on 2 cores
    python -m evaluate.mpc_budget --budgets 3,10 --seeds 1000-1019 --out /tmp/budget

Every budget is ``mpc:budget_ms=B`` (re-plans iterate until B ms are spent) on the reference task and the
scoreboard's evaluation tasks, scored in MuJoCo beside ``optimal`` (the shipped cache) and ``pinv``.
Writes ``budget.json`` (per-task torques and decision times), ``budget.csv`` (the table) and
``budget.png`` (the median and p90 of τ/τ_optimal against the median ms per decision) to ``--out``.
Timings are per decision on one core (a worker process each); they move with the machine, so the
outputs are a measurement, not byte-stable results.
"""

from __future__ import annotations

import csv
import json
import os
import sys
from typing import Any, Sequence

import numpy as np

from envs.cli import DefaultsFormatter, OneLineParser, parse_args, refuse, single_threaded
from envs.seeds import SCOREBOARD_SEEDS, parse_seeds

PROG = "python -m evaluate.mpc_budget"
DEFAULT_BUDGETS = (1.0, 3.0, 10.0, 30.0)


def budget_table(rows: list[dict[str, Any]], decisions: dict[str, dict[str, float]], budgets: Sequence[float]
                 ) -> list[dict[str, Any]]:
    """One row per budget: τ/τ_optimal (median, p90, max over tasks both solve), tasks worse than pinv,
    successes, and the decision times."""
    from envs import metrics
    from evaluate.compare import paired_ratios

    table = []
    for budget in budgets:
        label = f"mpc:budget_ms={budget:g}"
        to_optimal = metrics.summarize(paired_ratios(rows, label, "optimal", "random")
                                       + paired_ratios(rows, label, "optimal", "reference"))
        to_pinv = metrics.summarize(paired_ratios(rows, label, "pinv", "random")
                                    + paired_ratios(rows, label, "pinv", "reference"))
        ran = [r for r in rows if r["policy"] == label]
        t = decisions.get(label, {})
        table.append({"budget_ms": budget, "median_to_optimal": to_optimal.median,
                      "p90_to_optimal": to_optimal.p90, "max_to_optimal": to_optimal.max,
                      "worse_than_pinv": to_pinv.above_one, "tasks": len(ran),
                      "successes": sum(bool(r.get("success")) for r in ran),
                      "later_median_ms": t.get("later_median_ms"), "later_p99_ms": t.get("later_p99_ms"),
                      "first_median_ms": t.get("first_median_ms"), "episode_median_ms": t.get("episode_median_ms")})
    return table


def draw(table: list[dict[str, Any]], path: str) -> None:
    """The curve: median and p90 of τ/τ_optimal against the median ms per decision (log scale)."""
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ms = [row["later_median_ms"] for row in table]
    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=120)
    ax.plot(ms, [row["median_to_optimal"] for row in table], "o-", color="tab:blue", label="median over tasks")
    ax.plot(ms, [row["p90_to_optimal"] for row in table], "s--", color="tab:orange", label="p90 over tasks")
    for k, (row, x) in enumerate(zip(table, ms)):
        last = k == len(table) - 1  # its label to the left, inside the axes
        ax.annotate(f"{row['budget_ms']:g} ms budget", (x, row["median_to_optimal"]), textcoords="offset points",
                    xytext=(-4 if last else 4, -12), ha="right" if last else "left", fontsize=8)
    ax.axhline(1.0, color="0.3", lw=1, ls=":", label="off-line optimum (cache)")
    ax.set_xscale("log")
    ax.set_xticks(ms, [f"{x:.3g}" for x in ms])  # the measured times, no minor labels
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.set_xlabel("ms per decision (median, one core; decisions after the first)")
    ax.set_ylabel("torque / off-line optimum")
    ax.set_title("mpc: torque against computation per decision\n(MuJoCo, reference task + evaluation seeds)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    single_threaded()
    parser = OneLineParser(prog=PROG, description=__doc__.split("\n\n")[0], formatter_class=DefaultsFormatter)
    parser.add_argument("--budgets", default=",".join(f"{b:g}" for b in DEFAULT_BUDGETS),
                        help="ms per decision, comma separated")
    parser.add_argument("--seeds", default=f"{SCOREBOARD_SEEDS.start}-{SCOREBOARD_SEEDS.stop - 1}",
                        help="random-task seeds (evaluation seeds)")
    parser.add_argument("--out", default="results/mpc", help="output folder")
    parser.add_argument("--workers", type=int, default=2, help="worker processes")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parse_args(parser, argv)
    if isinstance(args, int):
        return args
    try:
        budgets = [float(b) for b in args.budgets.split(",") if b.strip()]
        if not budgets or any(not np.isfinite(b) or b <= 0 for b in budgets):
            raise ValueError
    except ValueError:
        return refuse(PROG, f"--budgets must be positive numbers of ms, got {args.budgets!r}")
    try:
        seeds = parse_seeds(args.seeds)
    except ValueError as err:
        return refuse(PROG, str(err))
    if args.workers < 1:
        return refuse(PROG, "--workers must be at least 1")
    from evaluate import scoreboard
    from evaluate.scoreboard import PolicyEntry

    entries = [PolicyEntry("pinv", "pinv"), PolicyEntry("optimal", "optimal", {"solve_missing": False})]
    entries += [PolicyEntry(f"mpc:budget_ms={b:g}", f"mpc:budget_ms={b:g}") for b in budgets]
    rows = scoreboard.evaluate(entries, {"reference": [None], "random": seeds}, workers=args.workers,
                               progress=not args.quiet)
    decisions = scoreboard.decision_times(rows)
    table = budget_table(rows, decisions, budgets)
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "budget.json"), "w") as f:
        json.dump({"budgets": budgets, "seeds": seeds, "table": table, "decision_ms": decisions, "episodes": rows},
                  f, indent=1)
        f.write("\n")
    with open(os.path.join(args.out, "budget.csv"), "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(table[0]))
        writer.writeheader()
        writer.writerows(table)
    draw(table, os.path.join(args.out, "budget.png"))
    print("| budget [ms] | ms per decision, median (p99) | / optimum: median | p90 | max | worse than pinv | "
          "success |\n|---:|---:|---:|---:|---:|---:|---:|")
    for row in table:
        print(f"| {row['budget_ms']:g} | {row['later_median_ms']:.1f} ({row['later_p99_ms']:.1f}) | "
              f"{row['median_to_optimal']:.4f} | {row['p90_to_optimal']:.4f} | {row['max_to_optimal']:.4f} | "
              f"{row['worse_than_pinv']} | {row['successes']}/{row['tasks']} |")
    print(f"wrote budget.json, budget.csv and budget.png to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
