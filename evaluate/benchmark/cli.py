"""The benchmark's command line and its markdown table."""

from __future__ import annotations

import json
import os
import sys
from typing import Any

from evaluate.benchmark.measurements import run


def _fmt(x: float) -> str:
    if x != x:  # NaN
        return ""
    if abs(x) >= 100:
        return f"{x:,.0f}"
    if abs(x) >= 10:
        return f"{x:.1f}"
    return f"{x:.3g}"


def markdown_table(results: dict[str, Any]) -> str:
    """The figures as a markdown table."""
    lines = ["| Benchmark | Value | Unit | Anchor | Anchor value | Ratio | Goal | Notes |",
             "|---|---:|---|---|---:|---:|---|---|"]
    for f in results["figures"]:
        ratio = f"{_fmt(f['ratio'])} {f['ratio_label']}".strip() if f["ratio"] == f["ratio"] else ""
        goal = f["goal"] + ("" if f["met"] is None else (" ✓" if f["met"] else " ✗"))
        lines.append(f"| {f['name']} | {_fmt(f['value'])} | {f['unit']} | {f['anchor_name']} | "
                     f"{_fmt(f['anchor_value'])} | {ratio} | {goal} | {f['notes']} |")
    meta = results["meta"]
    lines.append("")
    lines.append(f"One process pinned to core {meta['pinned_core']} (PPO and solver rows: up to 2 cores), best of "
                 f"{meta['repeats']} repeats; load average at the end {meta['load_average']}; "
                 f"numpy {meta['numpy']}, mujoco {meta['mujoco']}, gymnasium {meta['gymnasium']}.")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from envs.cli import OneLineParser, parse_args

    parser = OneLineParser(prog="python -m evaluate.benchmark", description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats and shorter runs (seconds, noisier)")
    parser.add_argument("--solver", action="store_true",
                        help="also measure the solver on 2 workers and from fresh processes (about 2 minutes; "
                             "nothing else should run on the cores)")
    parser.add_argument("--solver-chunk", type=int, default=128, metavar="N",
                        help="tasks per chunk of the solver's tasks/min row (default 128)")
    parser.add_argument("--twin-tasks", type=int, default=None, metavar="N",
                        help="tasks of the twin-vs-MuJoCo row (default 20, --quick 5)")
    parser.add_argument("--json", metavar="PATH", help="write the results (figures, repeats, metadata) as JSON")
    parser.add_argument("--twin-envs", default="256", metavar="N[,N...]",
                        help="batch sizes of the twin vector env rows (default 256)")
    args = parse_args(parser, argv)
    if isinstance(args, int):
        return args
    try:
        twin_envs = tuple(int(n) for n in args.twin_envs.split(",") if n.strip())
        if not twin_envs or any(n < 1 for n in twin_envs):
            raise ValueError
    except ValueError:
        parser.error(f"--twin-envs expects positive integers separated by commas, got {args.twin_envs!r}")
    if args.solver_chunk < 1 or (args.twin_tasks is not None and args.twin_tasks < 1):
        parser.error("--solver-chunk and --twin-tasks must be at least 1")
    if args.json and not os.path.isdir(os.path.dirname(os.path.abspath(args.json))):
        parser.error(f"--json: no folder for {args.json!r}")
    results = run(quick=args.quick, solver=args.solver, log=lambda msg: print(msg, file=sys.stderr, flush=True),
                  twin_envs=twin_envs, twin_tasks=args.twin_tasks or (5 if args.quick else 20),
                  solver_chunk=args.solver_chunk)
    print(markdown_table(results))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=1)
            f.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
