"""The ``path`` action mode's board and figures: ``python -m evaluate.path``.

On the reference task and the random tasks of ``--seeds`` (default the scoreboard's 1000–1099), in MuJoCo, through the
scoreboard (``evaluate.scoreboard``): ``mpc-path`` in ``action_mode="path"`` (the null speed and the reference's
correction along and across the line) and in ``"path_along"`` (along only, the one-component variant), and with
the card mode's network as its first-plan candidate instead of the path mode's; the path-mode network (``ppo-path``,
cloned from the path mode's optima with DAgger) alone and checked (``ppo-path-checked``); beside pinv, the card
mode's ``optimal`` (its cache) and ``mpc``, and the physical limit (``limit``, the tube OCP replayed in torque
mode). Per policy (``envs.metrics``' rule, tasks both solve): successes, the median per-task ratio to pinv,
to the limit (median, p90, max) and to the card mode's cache (median), the peak |τᵢ| of any tick and the decision
times of the run (workers share the cores). Then the decision times of ``mpc`` and ``mpc-path`` in one benchmark run
on one core (``evaluate.benchmark.timing.mpc_decision_times``, validation tasks 100–109), and the paper's figures of
``mpc-path`` on the reference task: the arm's motion, the joint angles and torques, and the hand's path inside its
tube. Everything in ``--out`` (default ``results/path``): ``board.json``, ``summary.txt``, ``summary.json``,
``path_motion.png``, ``path_joint_angles.png``, ``path_joint_torques.png``, ``path_hand_path.png``;
``--aggregate-only`` rewrites the summaries from ``board.json``.

A null-space law in a ``path`` mode acts with a zero path action, which is the card mode bit for bit
(``tests/test_path_mode.py``), so the card mode's rows are every other policy's path-mode rows too.
"""

from __future__ import annotations

import json
import os
import sys
import time
from typing import Any, Sequence

import numpy as np

from envs import metrics
from envs.cli import DefaultsFormatter, OneLineParser, check_workers_and_out, parse_args, refuse, single_threaded
from envs.seeds import SCOREBOARD_SEEDS, VALIDATION_SEEDS, parse_evaluation_seeds
from policies.registry import SHIPPED_MODEL_DIR

PROG = "python -m evaluate.path"
BASELINE, LIMIT, CACHE = "pinv", "limit", "optimal"
#: The board's policies: (label, spec, constructor keyword arguments).
POLICIES = (("pinv", "pinv", {}), ("optimal", "optimal", {"plan": "nominal", "solve_missing": False}),
            ("mpc", "mpc", {}), ("ppo-path", "ppo-path", {}), ("ppo-path-checked", "ppo-path-checked", {}),
            ("mpc-path", "mpc-path", {}), ("mpc-path (card network)", "mpc-path", {"network": SHIPPED_MODEL_DIR}),
            ("mpc-path (along only)", "mpc-path", {"action_mode": "path_along"}), ("limit", "limit", {}))
#: The benchmark run's tasks (validation seeds).
TIMING_SEEDS = tuple(VALIDATION_SEEDS[100:110])
#: The reference task's figures: these labels' episodes.
FIGURE_POLICIES = ("pinv", "optimal", "mpc-path", "limit")


def entries() -> list[Any]:
    from evaluate.scoreboard import PolicyEntry

    return [PolicyEntry(spec, label, dict(kwargs)) for label, spec, kwargs in POLICIES]


def aggregate(rows: Sequence[dict[str, Any]], task_set: str) -> list[dict[str, Any]]:
    """One row per policy on ``task_set``'s episodes: episodes, successes, torque_median [N·m·s], ratio_to_pinv (and
    the tasks worse than pinv, the largest ratio), ratio_to_limit (median, p90, max, tasks), ratio_to_cache (median),
    peak_torque (median, max) [N·m]."""
    mine = [r for r in rows if r.get("task") == task_set and r["status"] == "ok"]
    tasks = sorted({r["seed"] for r in mine}, key=str)
    solved = {label: {r["seed"]: r["episode_torque"] for r in mine if r["policy"] == label and r["success"]}
              for label, _, _ in POLICIES}

    def ratios(label: str, baseline: str) -> np.ndarray:
        return metrics.paired_ratios(metrics.torque_array(solved[label], tasks),
                                     metrics.torque_array(solved[baseline], tasks))

    table = []
    for label, _, _ in POLICIES:
        ran = [r for r in mine if r["policy"] == label]
        peaks = [r["episode_peak_torque"] for r in ran if r.get("episode_peak_torque") is not None]
        to_limit, to_pinv = ratios(label, LIMIT), ratios(label, BASELINE)
        table.append({"policy": label, "episodes": len(ran), "successes": len(solved[label]),
                      "torque_median": metrics.median(list(solved[label].values())),
                      "ratio_to_pinv": metrics.median(to_pinv), "worse_than_pinv": int((to_pinv > 1.0).sum()),
                      "ratio_to_pinv_max": float(np.max(to_pinv)) if to_pinv.size else None,
                      "ratio_to_limit": metrics.median(to_limit),
                      "ratio_to_limit_p90": float(np.percentile(to_limit, 90)) if to_limit.size else None,
                      "ratio_to_limit_max": float(np.max(to_limit)) if to_limit.size else None,
                      "limit_tasks": int(to_limit.size), "ratio_to_cache": metrics.median(ratios(label, CACHE)),
                      "peak_torque_median": metrics.median(peaks), "peak_torque_max": max(peaks) if peaks else None})
    return table


def format_summary(tables: dict[str, list[dict[str, Any]]], decisions: dict[str, Any], timing: dict[str, Any],
                   seeds: Sequence[int]) -> str:
    def cell(value: Any, fmt: str) -> str:
        return "—" if value is None else format(value, fmt)

    from policies.limit.cache import problem_config

    tube = problem_config("tube")
    lines = [f"Path-mode board: MuJoCo; ratios are medians over the tasks both solve (envs.metrics); limit = the tube "
             f"OCP ({100 * tube.tube:g} cm, ending within {100 * tube.final:g} cm) replayed open loop; cache = the card "
             f"mode's optimum (optimal)"]
    for name, table in tables.items():
        title = "reference task" if name == "reference" else f"{len(seeds)} random tasks, seeds {seeds[0]}–{seeds[-1]}"
        lines += ["", title, f"{'policy':<24} {'success':>8} {'torque med':>10} {'/pinv':>6} {'>pinv':>5} {'/limit':>6} "
                  f"{'p90':>6} {'max':>6} {'/cache':>6} {'peak med':>9} {'peak max':>9}"]
        for r in table:
            lines.append(f"{r['policy']:<24} {r['successes']:>4}/{r['episodes']:<3} {cell(r['torque_median'], '.1f'):>10} "
                         f"{cell(r['ratio_to_pinv'], '.3f'):>6} {r['worse_than_pinv']:>5} "
                         f"{cell(r['ratio_to_limit'], '.3f'):>6} "
                         f"{cell(r['ratio_to_limit_p90'], '.3f'):>6} {cell(r['ratio_to_limit_max'], '.3f'):>6} "
                         f"{cell(r['ratio_to_cache'], '.3f'):>6} {cell(r['peak_torque_median'], '.1f'):>9} "
                         f"{cell(r['peak_torque_max'], '.1f'):>9}")
    lines += ["", "decision times in the board's run (ms; workers share the cores): "
              + "; ".join(f"{k}: first median {v['first_median_ms']:.0f}, max {v['first_max_ms']:.0f}, later median "
                          f"{v.get('later_median_ms', float('nan')):.1f}, p99 {v.get('later_p99_ms', float('nan')):.1f}"
                          for k, v in decisions.items())]
    lines += [f"one benchmark run on one core, validation seeds {TIMING_SEEDS[0]}–{TIMING_SEEDS[-1]} (ms): "
              + "; ".join(f"{k}: first median {v['first_median_ms']:.0f}, max {v['first_max_ms']:.0f}, later median "
                          f"{v['later_median_ms']:.1f}, p99 {v['later_p99_ms']:.1f}, max {v['later_max_ms']:.1f}"
                          for k, v in timing.items())]
    return "\n".join(lines)


def draw_figures(out: str) -> list[str]:
    """The reference task's episodes of :data:`FIGURE_POLICIES` and the paper's figures of them."""
    from evaluate.figures import plot_joint_angles, plot_joint_torques, plot_motion
    from evaluate.limit import plot_hand_path
    from evaluate.rollout import make_env, run_episode

    shown, tubes = {}, {}
    for label, spec, kwargs in POLICIES:
        if label not in FIGURE_POLICIES:
            continue
        policy = entries()[[p[0] for p in POLICIES].index(label)].build()
        env = make_env("reference", policy)
        shown[label] = run_episode(policy, env, record=True)
        if label == "mpc-path":
            tubes[label] = env.unwrapped.settings.path_margin
        elif label == LIMIT:
            from policies.limit.cache import problem_config

            tubes[label] = problem_config("tube").tube
        env.close()
    names = ["path_motion.png", "path_joint_angles.png", "path_joint_torques.png", "path_hand_path.png"]
    plot_motion(shown, os.path.join(out, names[0]))
    plot_joint_angles(shown, os.path.join(out, names[1]))
    plot_joint_torques(shown, os.path.join(out, names[2]))
    plot_hand_path(shown, tubes, os.path.join(out, names[3]))
    return names


def build_parser() -> OneLineParser:
    parser = OneLineParser(prog=PROG, description=__doc__.split("\n\n")[0], formatter_class=DefaultsFormatter)
    parser.add_argument("--seeds", default=f"{SCOREBOARD_SEEDS.start}-{SCOREBOARD_SEEDS.stop - 1}",
                        help="random-task seeds (evaluation seeds 1000–9999), besides the reference task")
    parser.add_argument("--workers", type=int, default=2, help="worker processes")
    parser.add_argument("--out", default=os.path.join("results", "path"), help="output folder")
    parser.add_argument("--no-timing", action="store_true", help="skip the one-core benchmark run of the decisions")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--aggregate-only", action="store_true",
                        help="rewrite summary.txt/json from --out's board.json and summary.json, running nothing")
    return parser


def write_summary(out: str, rows: list[dict[str, Any]], seeds: Sequence[int], decisions: dict[str, Any],
                  timing: dict[str, Any]) -> None:
    """summary.txt and summary.json of ``rows`` (printed too)."""
    tables = {name: aggregate(rows, name) for name in ("reference", "random")}
    text = format_summary(tables, decisions, timing, seeds)
    print(text)
    with open(os.path.join(out, "summary.txt"), "w") as f:
        f.write(text + "\n")
    with open(os.path.join(out, "summary.json"), "w") as f:
        json.dump({"seeds": list(seeds), "tables": tables, "decision_ms": decisions, "benchmark": timing}, f, indent=1)
        f.write("\n")


def aggregate_only(out: str) -> int:
    """Rewrite summary.txt/json from ``out``/board.json and the timings of ``out``/summary.json (no episodes run)."""
    try:
        with open(os.path.join(out, "board.json")) as f:
            board = json.load(f)
        with open(os.path.join(out, "summary.json")) as f:
            previous = json.load(f)
        write_summary(out, board["episodes"], board["seeds"], previous["decision_ms"], previous["benchmark"])
    except (OSError, ValueError, KeyError) as err:
        return refuse(PROG, f"--aggregate-only needs board.json and summary.json in --out {out!r}: {err}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    single_threaded()
    args = parse_args(build_parser(), argv)
    if isinstance(args, int):
        return args
    if args.aggregate_only:
        return aggregate_only(args.out)
    try:
        seeds = parse_evaluation_seeds(args.seeds)
        if not seeds:
            raise ValueError("--seeds: give at least one random task")
        check_workers_and_out(args.workers, args.out)
    except ValueError as err:
        return refuse(PROG, str(err))
    from evaluate import scoreboard
    from evaluate.benchmark.timing import mpc_decision_times

    started = time.perf_counter()
    task_sets = {"reference": [None], "random": list(seeds)}
    rows = scoreboard.evaluate(entries(), task_sets, workers=args.workers, progress=not args.quiet)
    decisions = scoreboard.decision_times(rows)
    timing = {} if args.no_timing else {spec: mpc_decision_times(list(TIMING_SEEDS), spec)
                                        for spec in ("mpc", "mpc-path")}
    write_summary(args.out, rows, seeds, decisions, timing)
    with open(os.path.join(args.out, "board.json"), "w") as f:
        json.dump({"seeds": list(seeds), "policies": [p[0] for p in POLICIES], "episodes": rows}, f, indent=1,
                  allow_nan=False)
        f.write("\n")
    figures = draw_figures(args.out)
    print(f"\nwrote summary.txt, summary.json, board.json, {', '.join(figures)} to {args.out} "
          f"({time.perf_counter() - started:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
