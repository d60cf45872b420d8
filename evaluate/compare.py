"""Paired torque ratios between policies of a ``results.json``: ``python -m evaluate.compare``.

For every policy and every baseline, the median over random tasks of τ_policy/τ_baseline
(tasks where both succeed), plus the reference task's ratio; with several ``ppo:*`` rows
(training seeds) also their median and spread. ``--spread`` adds, per policy and baseline, the p90
and the largest of the random tasks' ratios and how many of them exceed 1 (worse than the baseline)::

    python -m evaluate.compare results/learning/results.json --baseline pinv rns optimal
    python -m evaluate.compare results/results.json --baseline optimal pinv --spread
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict

import numpy as np

from envs import metrics
from envs.cli import DefaultsFormatter, OneLineParser


def paired_ratios(episodes: list[dict], policy: str, baseline: str, task: str) -> list[float]:
    """τ_policy/τ_baseline per task of ``task`` ("reference" or "random"), over the tasks both solve
    (``envs.metrics``' default rule), in seed order."""
    torque = defaultdict(dict)
    for row in episodes:
        if row["task"] == task and row["status"] == "ok" and row["success"]:
            torque[row["policy"]][row["seed"]] = row["episode_torque"]
    return metrics.task_ratios(torque[policy], torque[baseline]).tolist()


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(prog="python -m evaluate.compare", description=__doc__.split("\n\n")[0],
                           formatter_class=DefaultsFormatter)
    parser.add_argument("results", help="a results.json written by python -m evaluate")
    parser.add_argument("--baseline", nargs="+", default=["pinv"], help="policies to divide by")
    parser.add_argument("--spread", action="store_true",
                        help="also each ratio's p90, max and the tasks above 1 (random tasks)")
    args = parser.parse_args(argv)
    try:
        with open(args.results) as f:
            episodes = json.load(f)["episodes"]
    except (OSError, ValueError, KeyError) as err:
        parser.error(f"cannot read {args.results}: {err}")
    policies = list(dict.fromkeys(row["policy"] for row in episodes))
    for baseline in args.baseline:
        if baseline not in policies:
            parser.error(f"baseline {baseline!r} is not in {args.results} (has {', '.join(policies)})")
    print(f"{'policy':16s}" + "".join(f"{'/' + b + ' random (ref)':>26s}" for b in args.baseline))
    medians = defaultdict(list)
    seeds = [p for p in policies if p == "ppo" or p.startswith("ppo:")]  # the training seeds' agents
    for policy in policies:
        cells = []
        for baseline in args.baseline:
            random = paired_ratios(episodes, policy, baseline, "random")
            reference = paired_ratios(episodes, policy, baseline, "reference")
            med = metrics.median(random)
            med = float("nan") if med is None else med
            if policy in seeds:
                medians[baseline].append(med)
            ref = f"{reference[0]:.3f}" if reference else "–"
            cells.append(f"{med:.3f} n={len(random):2d} ({ref})")
        print(f"{policy:16s}" + "".join(f"{c:>26s}" for c in cells))
    if args.spread:
        print()
        print(f"{'policy':16s}" + "".join(f"{'/' + b + ' p90  max  >1':>26s}" for b in args.baseline))
        for policy in policies:
            cells = []
            for baseline in args.baseline:
                s = metrics.summarize(paired_ratios(episodes, policy, baseline, "random"))
                cells.append(f"{s.p90:.3f} {s.max:.3f} {s.above_one:3d}" if s.tasks else "–")
            print(f"{policy:16s}" + "".join(f"{c:>26s}" for c in cells))
    if len(seeds) > 1:
        summary = [f"{np.median(medians[b]):.3f} [{min(medians[b]):.3f}–{max(medians[b]):.3f}]" for b in args.baseline]
        print(f"{'ppo seeds':16s}" + "".join(f"{s:>26s}" for s in summary) + "   (median [min–max] over seeds)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
