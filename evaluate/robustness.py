"""``python -m evaluate.robustness``: every policy under model error, a payload at the hand, from one command.

    python -m evaluate.robustness                     # the README's board: about an hour on 2 cores
    python -m evaluate.robustness --seeds 1000-1004 --payloads 0,100 --policies pinv,mpc --out /tmp/rb

MuJoCo carries a point mass at the hand (``payload_mass``: 0, 25, 50, 100 and 200 kg) on the
evaluation tasks 1000–1099, and the computed-torque controller's model of the robot is

* ``exact``: the plant's, the payload known;
* ``nominal``: the MJCF's robot, the payload unknown;
* ``estimated``: the MJCF's robot with the payload estimated on-line (``envs.estimator``), from
  velocities measured with ``--velocity-noise`` relative noise.

Every policy runs under each: ``pinv``, ``dme``, ``rns``, ``ppo`` and ``mpc`` (which plans on the
twin of the controller's model, so with the estimate), ``optimal`` (the shipped cache's optimum of
the unloaded robot, the plan that goes stale) and ``optimal-plant``, the optimum solved for the true
plant at each payload (the solver on the twin whose chain carries the payload, replayed in MuJoCo
with it), cached in ``OUT/optimal_plant_cache.json`` and solved here where missing (at 0 kg it is
the shipped cache's). At 0 kg the nominal model is the plant's, bit for bit, so the exact model's
episodes stand for it. Torques are MuJoCo's, on successful episodes only.

Then the estimator's error over time: ``pinv`` episodes with ``controller_model="estimated"`` at
each payload above 0, without noise and with ``--velocity-noise``.

Writes to ``--out`` ``board.json`` (the table, the comparisons, the estimator's errors and every
episode), ``board.csv`` (one line per episode), ``board.txt`` (what it prints), ``robustness.png``
(torque and success against payload) and ``estimator.png`` (the estimate's error against time);
``run_metadata.json`` (timings, not committed).
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from typing import Any, Sequence

import numpy as np

from envs.cli import DefaultsFormatter, OneLineParser, refuse, single_threaded
from envs.settings import CONTROLLER_MODELS
from envs.seeds import EVALUATION_SEEDS, SCOREBOARD_SEEDS, parse_seeds

PROG = "python -m evaluate.robustness"
DEFAULT_PAYLOADS = (0.0, 25.0, 50.0, 100.0, 200.0)
#: The board's policies (:func:`entries`).
POLICIES = ("pinv", "dme", "rns", "optimal", "optimal-plant", "ppo", "mpc")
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


# ------------------------------------------------------------------ the optimum of the true plant
def solve_plant_optima(path: str, payloads: Sequence[float], seeds: Sequence[int], workers: int) -> int:
    """Fill the cache at ``path`` with the true plant's optimum of every task at every payload (solved on the
    twin of the loaded plant, ``policies.solve_optimal``; at 0 kg the shipped cache's entries); returns how
    many it solved."""
    from policies.optimal.cache import DEFAULT_CACHE, CachedProfile, load_cache, store_results, task_key_for
    from policies.optimal.solver import SolverConfig
    from policies.solve_optimal import chunks, run_jobs

    cache, shipped = load_cache(path), load_cache(DEFAULT_CACHE)
    solved = 0
    for payload in payloads:
        kwargs = {"payload_mass": float(payload)}
        missing = [s for s in seeds if task_key_for(s, **kwargs) not in cache]
        if payload == 0.0:
            store_results(path, [CachedProfile(**shipped[key]) for key in map(task_key_for, missing) if key in shipped])
            cache = load_cache(path)
            missing = [s for s in missing if task_key_for(s) not in cache]
        if not missing:
            continue
        print(f"{PROG}: solving the true plant's optimum of {len(missing)} tasks at {payload:g} kg", flush=True)
        for results in run_jobs(chunks(missing, -(-len(missing) // workers)), SolverConfig(), kwargs, workers, None):
            store_results(path, results)
            solved += len(results)
    return solved


# ------------------------------------------------------------------------- the estimator
def estimate_trace(payload: float, noise: float, seed: int) -> list[float]:
    """The payload estimate [kg] after every agent step of ``pinv`` on task ``seed`` (estimated model)."""
    from evaluate.rollout import make_env
    from policies import PseudoInverse

    env = make_env("random", payload_mass=payload, controller_model="estimated", velocity_noise=noise)
    policy = PseudoInverse()
    obs, _ = env.reset(seed=seed)
    policy.reset(env)
    trace = []
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(policy.predict(obs)[0])
        trace.append(float(info["payload_estimate"]))
        done = terminated or truncated
    env.close()
    return trace


def _traces(job: tuple[float, float, list[int]]) -> list[list[float]]:
    payload, noise, seeds = job
    return [estimate_trace(payload, noise, seed) for seed in seeds]


def estimator_errors(payloads: Sequence[float], noises: Sequence[float], seeds: Sequence[int], workers: int,
                     agent_dt: float = 0.1) -> list[dict[str, Any]]:
    """The estimate's relative error |m̂/m − 1| at :data:`ESTIMATE_TIMES` over the tasks: one row per
    (payload, noise) with the median, p90 and max [%] at each time."""
    jobs = [(p, n, list(seeds[i::workers])) for p in payloads if p > 0 for n in noises for i in range(workers)]
    if workers > 1:
        from concurrent.futures import ProcessPoolExecutor
        from multiprocessing import get_context

        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            parts = list(pool.map(_traces, jobs))
    else:
        parts = [_traces(job) for job in jobs]
    rows = []
    for payload in (p for p in payloads if p > 0):
        for noise in noises:
            traces = [t for job, part in zip(jobs, parts) if job[:2] == (payload, noise) for t in part]
            row: dict[str, Any] = {"payload_mass": payload, "velocity_noise": noise, "tasks": len(traces)}
            for t in ESTIMATE_TIMES:
                k = int(round(t / agent_dt)) - 1
                errors = [100.0 * abs(trace[min(k, len(trace) - 1)] / payload - 1.0) for trace in traces]
                row[f"{t:g}s"] = {"median": float(np.median(errors)), "p90": float(np.percentile(errors, 90)),
                                  "max": float(np.max(errors))}
            rows.append(row)
    return rows


# ---------------------------------------------------------------------------- aggregates
def _torques(rows: list[dict[str, Any]], variant: str, label: str) -> dict[int, float]:
    """{seed: episode torque} of the successful episodes of ``label`` in ``variant``."""
    return {r["seed"]: r["episode_torque"] for r in rows if r.get("variant") == variant and r["policy"] == label
            and r["status"] == "ok" and r["success"]}


def paired_ratio(rows: list[dict[str, Any]], a: tuple[str, str], b: tuple[str, str]) -> tuple[float | None, int]:
    """(median over the tasks both solve of τ_a/τ_b, how many) for (variant, label) pairs ``a`` and ``b``."""
    ta, tb = _torques(rows, *a), _torques(rows, *b)
    ratios = [ta[s] / tb[s] for s in ta if s in tb]
    return (float(np.median(ratios)) if ratios else None), len(ratios)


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
                              "torque_median": float(np.median(torque)) if torque else None,
                              "median_ratio_to_pinv": ratio, "diverged": int(sum(bool(r["diverged"]) for r in mine)),
                              "worst_hand_error_mm": _worst_mm(mine),
                              "worst_feasible_hand_error_mm": _worst_mm([r for r in mine if r["seed"] not in excluded])})
    return table


def comparisons(rows: list[dict[str, Any]], labels: Sequence[str], payloads: Sequence[float],
                models: Sequence[str], seeds: Sequence[int], infeasible: dict[float, list[int]]) -> dict[str, Any]:
    """The issue's comparisons, per payload (where the board has the rows):

    * ``mpc_estimated_to_known``: median per-task τ(mpc, estimated)/τ(mpc, exact);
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
                shared = [s for s in mine if s in base]
                entry[key] = (float(np.median([mine[s] for s in shared]) / np.median([base[s] for s in shared]))
                              if shared else None)
        if "exact" in models:
            entry["infeasible"] = infeasible[payload]
            entry["pinv_exact_failures"] = sorted(set(seeds) - set(_torques(rows, v["exact"], BASELINE)))
        out[f"{payload:g}"] = entry
    return out


# ---------------------------------------------------------------------------------- text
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
        for key in ("mpc_estimated_to_known", "mpc_estimated_to_plant_optimum", "mpc_estimated_to_stale_optimum"):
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


# ------------------------------------------------------------------------------- figures
def draw_board(table: list[dict[str, Any]], models: Sequence[str], path: str) -> None:
    """Median torque and success against payload, a line per policy, a line style per controller model."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.4), dpi=120)
    FigureCanvasAgg(fig)
    ax_t, ax_s = fig.subplots(1, 2)
    styles = {"exact": "-", "nominal": "--", "estimated": ":"}
    labels = list(dict.fromkeys(r["policy"] for r in table))
    colours = {label: f"C{i}" for i, label in enumerate(labels)}
    for label in labels:
        for model in models:
            rows = sorted((r for r in table if r["policy"] == label and r["controller_model"] == model),
                          key=lambda r: r["payload_mass"])
            if not rows:
                continue
            x = [r["payload_mass"] for r in rows]
            ax_t.plot(x, [np.nan if r["torque_median"] is None else r["torque_median"] for r in rows],
                      styles[model], marker="o", ms=3, color=colours[label])
            ax_s.plot(x, [100.0 * r["successes"] / r["episodes"] for r in rows], styles[model], marker="o", ms=3,
                      color=colours[label])
    for label in labels:
        ax_t.plot([], [], "-", color=colours[label], label=label)
    for model in models:
        ax_t.plot([], [], styles[model], color="0.3", label=f"controller model: {model}")
    ax_t.set_xlabel("payload at the hand [kg]")
    ax_t.set_ylabel("median torque ∫Σ|τ|dt [N·m·s] (successful tasks)")
    ax_s.set_xlabel("payload at the hand [kg]")
    ax_s.set_ylabel("successful tasks [%]")
    ax_s.set_ylim(min([95.0] + [100.0 * r["successes"] / r["episodes"] - 5.0 for r in table]), 101.0)
    ax_t.set_title("torque (MuJoCo)")
    ax_s.set_title("success (final error < 1 cm, tracking < 5 cm)")
    for ax in (ax_t, ax_s):
        ax.grid(True, alpha=0.3)
    ax_t.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path)


def draw_estimator(estimator: list[dict[str, Any]], path: str) -> None:
    """The estimate's relative error against time: median (line) and max (band top) per payload and noise."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.8, 4.4), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    payloads = list(dict.fromkeys(r["payload_mass"] for r in estimator))
    for row in estimator:
        colour = f"C{payloads.index(row['payload_mass'])}"
        style = "-" if row["velocity_noise"] == 0 else "--"
        median = [max(row[f"{t:g}s"]["median"], 1e-12) for t in ESTIMATE_TIMES]
        worst = [max(row[f"{t:g}s"]["max"], 1e-12) for t in ESTIMATE_TIMES]
        ax.plot(ESTIMATE_TIMES, median, style, marker="o", ms=3, color=colour,
                label=f"{row['payload_mass']:g} kg, noise {row['velocity_noise']:g}: median")
        ax.plot(ESTIMATE_TIMES, worst, style, color=colour, alpha=0.35, lw=1)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("|estimate / payload − 1| [%] (thin: max over tasks)")
    ax.set_title("on-line payload estimate (pinv's motion, MuJoCo)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)


# ---------------------------------------------------------------------------------- main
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




def main(argv: Sequence[str] | None = None) -> int:
    single_threaded()
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    if args.aggregate_only:
        return aggregate_only(args.out)
    try:
        seeds = parse_seeds(args.seeds)
        payloads = _numbers(args.payloads, "--payloads")
        models = _names(args.models, "--models", CONTROLLER_MODELS)
        labels = _names(args.policies, "--policies", POLICIES)
    except ValueError as err:
        return refuse(PROG, str(err))
    if not seeds or any(s not in EVALUATION_SEEDS for s in seeds):
        return refuse(PROG, f"--seeds must be evaluation seeds ({EVALUATION_SEEDS.start}–{EVALUATION_SEEDS.stop - 1})")
    if not (math.isfinite(args.velocity_noise) and args.velocity_noise >= 0):
        return refuse(PROG, f"--velocity-noise must be a non-negative number, got {args.velocity_noise}")
    if args.workers < 1:
        return refuse(PROG, "--workers must be at least 1")
    if BASELINE not in labels:
        labels.insert(0, BASELINE)  # the ratios' baseline
    try:
        os.makedirs(args.out, exist_ok=True)
    except OSError as err:
        return refuse(PROG, f"cannot create --out {args.out!r}: {err.strerror or err}")
    from evaluate import scoreboard

    started = time.perf_counter()
    plant_cache = os.path.join(args.out, PLANT_CACHE)
    solved = solve_plant_optima(plant_cache, payloads, seeds, args.workers) if "optimal-plant" in labels else 0
    solve_seconds = time.perf_counter() - started
    rows = scoreboard.evaluate(entries(labels, plant_cache), {"random": list(seeds)}, workers=args.workers,
                               progress=not args.quiet, variants=variants(payloads, models, args.velocity_noise))
    decision_ms = scoreboard.decision_times(rows)
    rows = with_zero_nominal(rows, models)
    board_seconds = time.perf_counter() - started - solve_seconds
    noises = sorted({0.0, args.velocity_noise}) if "estimated" in models else []
    estimator = estimator_errors(payloads, noises, seeds, args.workers)
    meta = {"seeds": list(seeds), "payloads": payloads, "models": models, "policies": labels,
            "velocity_noise": args.velocity_noise, "variants": variants(payloads, models, args.velocity_noise),
            "plant_cache": os.path.basename(plant_cache)}
    written = write_outputs(args.out, meta, rows, estimator)
    with open(os.path.join(args.out, "run_metadata.json"), "w") as f:
        json.dump({"argv": list(sys.argv[1:] if argv is None else argv), "workers": args.workers,
                   "solved_optima": solved, "solve_seconds": round(solve_seconds, 1),
                   "board_seconds": round(board_seconds, 1), "total_seconds": round(time.perf_counter() - started, 1),
                   "decision_ms": decision_ms}, f, indent=1)
        f.write("\n")
    print(f"\nwrote {', '.join(written)} and run_metadata.json to {args.out} ({time.perf_counter() - started:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
