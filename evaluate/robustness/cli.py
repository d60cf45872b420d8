"""The robustness board's command line and files (see :mod:`evaluate.robustness`)."""

from __future__ import annotations

import json
import math
import os
import sys
import time
from typing import Any, Sequence

from envs.cli import DefaultsFormatter, OneLineParser, parse_args, refuse, single_threaded
from envs.settings import CONTROLLER_MODELS
from envs.seeds import EVALUATION_SEEDS, SCOREBOARD_SEEDS, parse_seeds
from evaluate.robustness.aggregate import board_table, comparisons, infeasible_tasks
from evaluate.robustness.plots import draw_board, draw_estimator
from evaluate.robustness.run import run_board
from evaluate.robustness.settings import (BASELINE, DEFAULT_NOISE, DEFAULT_PAYLOADS, DEFINITIONS, PLANT_CACHE,
                                          EXTRA_POLICIES, POLICIES, PROG, variants)
from evaluate.robustness.text import format_board

def _numbers(text: str, name: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ValueError(f"{name} must be comma-separated numbers, got {text!r}") from None
    if not values or any(not math.isfinite(v) or v < 0 for v in values):
        raise ValueError(f"{name} must be non-negative finite numbers, got {text!r}")
    return list(dict.fromkeys(values))


def _names(text: str, name: str, allowed: Sequence[str]) -> list[str]:
    values = [v.strip() for v in text.split(",") if v.strip()]
    unknown = [v for v in values if v not in allowed]
    if not values or unknown:
        raise ValueError(f"{name}: unknown {', '.join(map(repr, unknown)) or 'empty list'}; choose from "
                         f"{', '.join(allowed)}")
    return list(dict.fromkeys(values))


def build_parser() -> OneLineParser:
    parser = OneLineParser(prog=PROG, description=__doc__.split("\n\n")[0], formatter_class=DefaultsFormatter)
    parser.add_argument("--out", default="results/robustness", help="output folder")
    parser.add_argument("--seeds", default=f"{SCOREBOARD_SEEDS.start}-{SCOREBOARD_SEEDS.stop - 1}",
                        help="random-task seeds (evaluation seeds 1000–9999)")
    parser.add_argument("--payloads", default=",".join(f"{p:g}" for p in DEFAULT_PAYLOADS), help="kg, comma separated")
    parser.add_argument("--models", default=",".join(CONTROLLER_MODELS), help="controller models, comma separated")
    parser.add_argument("--policies", default=",".join(POLICIES), help="policies, comma separated")
    parser.add_argument("--velocity-noise", type=float, default=DEFAULT_NOISE,
                        help="relative noise on the estimator's velocities (controller_model=estimated)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--aggregate-only", action="store_true",
                        help="rewrite the tables and figures from --out's board.json, running nothing")
    return parser


def write_outputs(out: str, meta: dict[str, Any], rows: list[dict[str, Any]], estimator: list[dict[str, Any]]
                  ) -> list[str]:
    """Aggregate ``rows`` and write the board's files to ``out`` (printing its text); the files' names."""
    from evaluate import scoreboard

    meta = {**meta, "definitions": DEFINITIONS}
    labels, payloads, models, seeds = meta["policies"], meta["payloads"], meta["models"], meta["seeds"]
    infeasible = infeasible_tasks(rows, labels, payloads, seeds) if "exact" in models else {}
    table = board_table(rows, labels, payloads, models, infeasible)
    comps = comparisons(rows, labels, payloads, models, seeds, infeasible)
    text = format_board(table, comps, estimator, models, seeds, meta["velocity_noise"])
    print(text)
    with open(os.path.join(out, "board.json"), "w") as f:
        json.dump({"metadata": meta, "table": table, "comparisons": comps, "estimator": estimator, "episodes": rows},
                  f, indent=1, allow_nan=False)
        f.write("\n")
    scoreboard.write_csv(os.path.join(out, "board.csv"), rows, ("variant",) + scoreboard.CSV_COLUMNS)
    with open(os.path.join(out, "board.txt"), "w") as f:
        f.write(text + "\n")
    draw_board(table, models, os.path.join(out, "robustness.png"))
    written = ["board.json", "board.csv", "board.txt", "robustness.png"]
    if estimator:
        draw_estimator(estimator, os.path.join(out, "estimator.png"))
        written.append("estimator.png")
    return written


def aggregate_only(out: str) -> int:
    """Rewrite the board's table, comparisons, text and figures from ``out``/board.json (no episodes run)."""
    try:
        with open(os.path.join(out, "board.json")) as f:
            board = json.load(f)
        meta, rows, estimator = board["metadata"], board["episodes"], board["estimator"]
    except (OSError, ValueError, KeyError) as err:
        return refuse(PROG, f"--aggregate-only needs a board.json in --out {out!r}: {err}")
    meta["payloads"] = [float(p) for p in meta["payloads"]]
    written = write_outputs(out, meta, rows, estimator)
    print(f"\nrewrote {', '.join(written)} in {out} from its episodes")
    return 0


def _validated(args: Any) -> tuple[list[int], list[float], list[str], list[str]]:
    """(seeds, payloads, models, policies) from the parsed flags; ValueError with the one-line reason."""
    seeds = parse_seeds(args.seeds)
    payloads = _numbers(args.payloads, "--payloads")
    models = _names(args.models, "--models", CONTROLLER_MODELS)
    labels = _names(args.policies, "--policies", POLICIES + EXTRA_POLICIES)
    if not seeds or any(s not in EVALUATION_SEEDS for s in seeds):
        raise ValueError(f"--seeds must be evaluation seeds ({EVALUATION_SEEDS.start}–{EVALUATION_SEEDS.stop - 1})")
    if not (math.isfinite(args.velocity_noise) and args.velocity_noise >= 0):
        raise ValueError(f"--velocity-noise must be a non-negative number, got {args.velocity_noise}")
    if args.workers < 1:
        raise ValueError("--workers must be at least 1")
    if BASELINE not in labels:
        labels.insert(0, BASELINE)  # the ratios' baseline
    return seeds, payloads, models, labels


def main(argv: Sequence[str] | None = None) -> int:
    single_threaded()
    args = parse_args(build_parser(), argv)
    if isinstance(args, int):
        return args
    if args.aggregate_only:
        return aggregate_only(args.out)
    try:
        seeds, payloads, models, labels = _validated(args)
    except ValueError as err:
        return refuse(PROG, str(err))
    try:
        os.makedirs(args.out, exist_ok=True)
    except OSError as err:
        return refuse(PROG, f"cannot create --out {args.out!r}: {err.strerror or err}")
    started = time.perf_counter()
    plant_cache = os.path.join(args.out, PLANT_CACHE)
    rows, estimator, timings = run_board(labels, seeds, payloads, models, args.velocity_noise, plant_cache,
                                         args.workers, progress=not args.quiet)
    meta = {"seeds": list(seeds), "payloads": payloads, "models": models, "policies": labels,
            "velocity_noise": args.velocity_noise, "variants": variants(payloads, models, args.velocity_noise),
            "plant_cache": os.path.basename(plant_cache)}
    written = write_outputs(args.out, meta, rows, estimator)
    with open(os.path.join(args.out, "run_metadata.json"), "w") as f:
        json.dump({"argv": list(sys.argv[1:] if argv is None else argv), "workers": args.workers, **timings,
                   "total_seconds": round(time.perf_counter() - started, 1)}, f, indent=1)
        f.write("\n")
    print(f"\nwrote {', '.join(written)} and run_metadata.json to {args.out} ({time.perf_counter() - started:.0f} s)")
    return 0
