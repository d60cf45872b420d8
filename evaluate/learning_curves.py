"""Learning curves of the from-scratch and from-the-clone agents: ``python -m evaluate.learning_curves``.

Each curve is one training config run with 3 seeds (:data:`CURVES`, the one place they are written).
Every run's EvalCallback measured, in MuJoCo on validation seeds 900–949, the median over tasks of the
agent's torque over pinv's (a failed task counting as ∞; ``train.evaluation``) against env steps; this
draws the median over the seeds with a min–max band, and the same median ratio of pinv, dme, dme-hold,
rns, the shipped agent and the per-task optimum on the same tasks as horizontal lines, and writes a
table beside it. Outputs in ``--out`` (default ``results/learning_curves/``):

* ``learning_curves.png``: the figure; ``table.md`` and ``table.csv``: per curve and seed, the steps,
  the final and the best evaluation (the run's ``best/``) and the wall time, and the lines' values;
* ``curves.csv``: every evaluation of every run (what the figure draws; ``--plot-only`` redraws from it);
* ``baselines.json``: the lines, measured here once (``--remeasure`` again); the optimum's profiles of
  the 50 tasks are the profile set ``optimal_profiles/`` (solved with ``python -m policies.solve_optimal
  --dataset`` where it lacks a task; its MuJoCo replays are the optimum's torques).

The runs are ``RUNS/ALGO/NAME_sSEED`` (``--runs``, default ``runs/curves``); ``--train`` trains the
missing ones first (one after another, with the commands :func:`train_commands` prints), and without it
a missing run is an error that names its command. ``--resume`` continues a run that has fewer steps
than its curve asks for.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import shlex
import subprocess
import sys
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from envs import metrics
from envs.cli import OneLineParser, refuse, single_threaded

PROG = "python -m evaluate.learning_curves"
REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT_OUT = os.path.join("results", "learning_curves")
DEFAULT_RUNS = os.path.join("runs", "curves")
#: The lines: (label, policy spec); the optimum's cache is added by :func:`measure_baselines`.
BASELINES = (("pinv", "pinv"), ("dme", "dme"), ("dme-hold", "dme-hold"), ("rns", "rns"),
             ("shipped ppo (clone + DAgger + PPO)", "ppo"))
OPTIMAL_LABEL = "optimal (per task, off-line)"


@dataclass(frozen=True)
class Curve:
    """One learning curve: a config trained with several seeds.

    Attributes:
        label: the legend's name.
        name: the run folders' prefix (``RUNS/ALGO/NAME_sSEED``).
        config: the training config (``python -m train --config``).
        timesteps: the algorithm's timesteps (``-n``) of every seed's run (env steps / ``knot_hold`` in
            "null_knots" mode).
        seeds: training seeds (``--seed``).
        longer: the first seed's run continued (``--resume``) to this many steps (None: not).
    """

    label: str
    name: str
    config: str
    timesteps: int
    seeds: tuple[int, ...] = (0, 1, 2)
    longer: int | None = None
    algo: str = "ppo"


#: The budgets of the README's figure: the from-scratch protocol for PPO (10M env steps per seed, the first seed
#: continued to 20M), 2M for SAC (its Optuna trials' budget was 0.5M) and 5M for PPO from the clone.
CURVES = (
    Curve("PPO from scratch", "ppo-scratch", "train/configs/ppo_scratch.yml", 10_000_000, longer=20_000_000),
    Curve("SAC from scratch", "sac-scratch", "train/configs/sac_scratch.yml", 2_000_000, algo="sac"),
    Curve("PPO from the clone (5,120 tasks)", "ppo-clone", "train/configs/ppo_clone.yml", 5_000_000),
)
#: The ``path`` action mode's curves (``--mode path``): the card mode's from-scratch budgets and tuned settings,
#: the agent's action the null speed and the path action (``policies.action_modes``' "path").
PATH_CURVES = (
    Curve("PPO from scratch, path mode", "ppo-path-scratch", "train/configs/ppo_path_scratch.yml", 10_000_000),
    Curve("SAC from scratch, path mode", "sac-path-scratch", "train/configs/sac_path_scratch.yml", 2_000_000,
          algo="sac"),
)
#: The curve sets of ``--mode`` and their default output folders.
CURVE_SETS = {"card": (CURVES, DEFAULT_OUT), "path": (PATH_CURVES, os.path.join("results", "learning_curves_path"))}
#: The path mode's extra lines, in their env (``action_mode="path"``): the shipped path-mode network and mpc-path.
PATH_BASELINES = (("shipped ppo-path (clone + DAgger)", "ppo-path"), ("mpc-path", "mpc-path"))


# ------------------------------------------------------------------------- runs
def run_folder(runs: str, curve: Curve, seed: int) -> str:
    return os.path.join(runs, curve.algo, f"{curve.name}_s{seed}")


def target_steps(curve: Curve, seed: int) -> int:
    return curve.longer if curve.longer and seed == curve.seeds[0] else curve.timesteps


def trained_steps(folder: str) -> int:
    """Env steps a run folder's agent has trained (0: no finished run)."""
    path = os.path.join(folder, "metadata.json")
    if not os.path.isfile(path):
        return 0
    with open(path) as f:
        return int(json.load(f).get("num_timesteps", 0))


def train_commands(runs: str, curve: Curve, seed: int) -> list[list[str]]:
    """The ``python -m train`` invocations that bring one run to its curve's steps (none if it is there)."""
    folder = run_folder(runs, curve, seed)
    done, target = trained_steps(folder), target_steps(curve, seed)
    if done >= target:
        return []
    if done == 0:
        first = [sys.executable, "-m", "train", "--config", curve.config, "--seed", str(seed), "-f", runs,
                 "--name", os.path.basename(folder), "-n", str(curve.timesteps), "--no-progress-bar"]
        more = [[sys.executable, "-m", "train", "--resume", folder, "-n", str(target - curve.timesteps),
                 "--no-progress-bar"]] if target > curve.timesteps else []
        return [first, *more]
    return [[sys.executable, "-m", "train", "--resume", folder, "-n", str(target - done), "--no-progress-bar"]]


def read_run(folder: str) -> dict[str, Any]:
    """A run's evaluation log: env_steps [E], median_ratio [E], wall_seconds [E], task_seeds [S]."""
    path = os.path.join(folder, "evaluations.npz")
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path} not found (train the run first, or --train)")
    with np.load(path) as log:
        if "median_ratio" not in log.files:
            raise ValueError(f"{path} has no median_ratio (not a log of train.evaluation)")
        return {key: log[key] for key in ("env_steps", "median_ratio", "wall_seconds", "task_seeds")}


def curve_rows(runs: str, curves: Sequence[Curve] | None = None) -> list[dict[str, Any]]:
    """One row per evaluation of every run (of :data:`CURVES` unless ``curves``): curve, seed, env_steps,
    median_ratio, wall_seconds."""
    rows = []
    for curve in curves or CURVES:
        for seed in curve.seeds:
            log = read_run(run_folder(runs, curve, seed))
            for t, ratio, wall in zip(log["env_steps"], log["median_ratio"], log["wall_seconds"]):
                rows.append({"curve": curve.label, "seed": seed, "env_steps": int(t), "median_ratio": float(ratio),
                             "wall_seconds": round(float(wall), 1)})
    return rows


def eval_seeds(runs: str, curves: Sequence[Curve] | None = None) -> list[int]:
    """The validation seeds every run was evaluated on (ValueError if the runs differ)."""
    seen = {tuple(read_run(run_folder(runs, c, s))["task_seeds"].tolist()) for c in curves or CURVES for s in c.seeds}
    if len(seen) != 1:
        raise ValueError(f"the runs were evaluated on different seeds: {sorted(seen)}")
    return list(seen.pop())


# ------------------------------------------------------------------------- the lines
def measure_baselines(seeds: list[int], profiles: str, workers: int,
                      lines: Sequence[tuple[str, str]] = BASELINES) -> dict[str, Any]:
    """The median torque ratio to pinv of every line of ``lines`` on ``seeds``, in MuJoCo (failed tasks as ∞); the
    optimum's from the profile set ``profiles`` (its MuJoCo replays), solved first where it lacks a seed."""
    from evaluate import scoreboard
    from evaluate.scoreboard import PolicyEntry
    from policies import profile_set

    missing = sorted(set(seeds) - set(profile_set.solved_seeds(profiles))) if os.path.isdir(profiles) else seeds
    if missing:
        command = [sys.executable, "-m", "policies.solve_optimal", "--dataset", profiles, "--seeds",
                   ",".join(map(str, missing)), "--workers", str(workers)]
        print("solving the optimum of the eval tasks:", shlex.join(command), flush=True)
        subprocess.run(command, check=True)
    rows = scoreboard.evaluate([PolicyEntry(spec=spec, label=label) for label, spec in lines],
                               {"random": list(seeds)}, workers=workers, progress=False)
    torque = {label: {r["seed"]: (r["episode_torque"], bool(r["success"])) for r in rows if r["policy"] == label}
              for label, _ in lines}
    pinv = np.array([torque["pinv"][s][0] if torque["pinv"][s][1] else np.nan for s in seeds])
    solved = profile_set.load(profiles)
    index = {int(s): k for k, s in enumerate(solved.seed)}
    torque[OPTIMAL_LABEL] = {s: (float(solved.episode_torque[index[s]]), bool(solved.success[index[s]]))
                             for s in seeds}
    out: dict[str, Any] = {"seeds": list(seeds), "optimal_profiles": os.path.relpath(profiles, REPO_ROOT), "lines": {}}
    for label, spec in [*lines, (OPTIMAL_LABEL, "optimal (profile set)")]:
        values = np.array([torque[label][s][0] for s in seeds])
        success = np.array([torque[label][s][1] for s in seeds])
        # failed="worst", as training's checkpoint selection: the lines compare with the curves' numbers.
        ratio = metrics.median(metrics.paired_ratios(np.where(success, values, np.nan), pinv, failed="worst"))
        out["lines"][label] = {"spec": spec, "median_ratio": round(math.nan if ratio is None else ratio, 4),
                               "successes": int(success.sum())}
    return out


# ------------------------------------------------------------------------- figure and table
def by_curve(rows: Sequence[dict[str, Any]]) -> dict[str, dict[int, list[tuple[int, float, float]]]]:
    """{curve: {seed: [(env_steps, median_ratio, wall_seconds), ...]}} in step order."""
    out: dict[str, dict[int, list[tuple[int, float, float]]]] = {}
    for r in rows:
        out.setdefault(r["curve"], {}).setdefault(int(r["seed"]), []).append(
            (int(r["env_steps"]), float(r["median_ratio"]), float(r["wall_seconds"])))
    for seeds in out.values():
        for points in seeds.values():
            points.sort()
    return out


def band(seeds: dict[int, list[tuple[int, float, float]]]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                                                     np.ndarray]:
    """Steps, median, min, max over the seeds evaluated at each step, and how many seeds were [T]."""
    steps = sorted({t for points in seeds.values() for t, _, _ in points})
    values = [[r for points in seeds.values() for t, r, _ in points if t == step] for step in steps]
    finite = [np.minimum(v, 1e9) for v in values]
    return (np.array(steps), np.array([np.median(v) for v in finite]), np.array([np.min(v) for v in finite]),
            np.array([np.max(v) for v in finite]), np.array([len(v) for v in values]))


def plot(rows: Sequence[dict[str, Any]], baselines: dict[str, Any], path: str) -> None:
    """The figure: each curve's median over seeds with a min–max band, the lines dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9.0, 5.5))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    top = 1.6
    for k, (label, seeds) in enumerate(by_curve(rows).items()):
        steps, median, low, high, count = band(seeds)
        color = colors[k % len(colors)]
        ax.plot(steps / 1e6, np.minimum(median, top), color=color, lw=2,
                label=f"{label} (median of {len(seeds)} seeds, band min–max)")
        ax.fill_between(steps / 1e6, np.minimum(low, top), np.minimum(high, top), color=color, alpha=0.2, lw=0)
        alone = count == 1
        if alone.any() and not alone.all():
            ax.plot(steps[alone] / 1e6, np.minimum(median[alone], top), color=color, lw=2, ls=":")
    grays = ("#000000", "#8c564b", "#bcbd22", "#7f7f7f", "#e377c2", "#17becf")
    labels, gap, last = [], 0.025 * (top - 0.4), -math.inf  # label heights at least `gap` apart, in value order
    for k, (label, line) in sorted(enumerate(baselines["lines"].items()), key=lambda e: e[1][1]["median_ratio"]):
        last = max(line["median_ratio"], last + gap)
        labels.append((k, label, line["median_ratio"], last))
    for k, label, value, y in labels:
        ax.axhline(value, color=grays[k % len(grays)], ls="--", lw=1)
        ax.annotate(f"{label} {value:.3f}", (1.0, y), xycoords=("axes fraction", "data"), xytext=(4, 0),
                    textcoords="offset points", va="center", fontsize=8, color=grays[k % len(grays)])
    seeds = baselines["seeds"]
    ax.set_xlabel("env steps [millions]")
    ax.set_ylabel("median over tasks of torque / pinv's torque")
    ax.set_title(f"Learning curves in MuJoCo, validation seeds {min(seeds)}–{max(seeds)} (failed task = ∞; "
                 f"clipped at {top})", fontsize=10)
    ax.set_ylim(0.4, top)
    ax.set_xlim(left=0)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def summary(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per curve and seed: steps, the final and the best evaluation, the wall time."""
    out = []
    for label, seeds in by_curve(rows).items():
        for seed, points in seeds.items():
            steps, ratios, walls = zip(*points)
            best = int(np.argmin(ratios))
            out.append({"curve": label, "seed": seed, "env_steps": steps[-1], "final_ratio": round(ratios[-1], 4),
                        "best_ratio": round(ratios[best], 4), "best_at": steps[best],
                        "wall_minutes": round(walls[-1] / 60.0, 1)})
    return out


def _ratio(value: float) -> str:
    return "∞" if not math.isfinite(value) else f"{value:.3f}"


def table_markdown(rows: Sequence[dict[str, Any]], baselines: dict[str, Any]) -> str:
    """The table beside the figure (Markdown)."""
    seeds = baselines["seeds"]
    lines = [f"Median over validation tasks {min(seeds)}–{max(seeds)} of torque / pinv's torque, in MuJoCo "
             f"(a failed task counts as ∞). Final: the last evaluation; best: the lowest evaluation (the run's "
             f"`best/`). Wall time on 2 shared cores.", "",
             "| curve | seeds | env steps | final ratio per seed | median | best ratio per seed | median | "
             "wall time per seed [min] |", "|---|---|---:|---|---:|---|---:|---|"]
    per = summary(rows)
    for label in dict.fromkeys(r["curve"] for r in per):
        mine = [r for r in per if r["curve"] == label]
        final, best = [r["final_ratio"] for r in mine], [r["best_ratio"] for r in mine]
        cells = [label, ", ".join(str(r["seed"]) for r in mine),
                 " / ".join(format(r["env_steps"] / 1e6, "g") + "M" for r in mine),
                 " / ".join(map(_ratio, final)), _ratio(float(np.median(final))),
                 " / ".join(map(_ratio, best)), _ratio(float(np.median(best))),
                 " / ".join(format(r["wall_minutes"], "g") for r in mine)]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "| line | median ratio | successes |", "|---|---:|---:|"]
    for label, line in baselines["lines"].items():
        lines.append(f"| {label} | {_ratio(line['median_ratio'])} | {line['successes']}/{len(seeds)} |")
    return "\n".join(lines) + "\n"


def write_csv(path: str, rows: Sequence[dict[str, Any]]) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def read_csv(path: str) -> list[dict[str, Any]]:
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path} not found (run without --plot-only first)")
    with open(path, newline="") as f:
        return [{**r, "seed": int(r["seed"]), "env_steps": int(r["env_steps"]), "median_ratio": float(r["median_ratio"]),
                 "wall_seconds": float(r["wall_seconds"])} for r in csv.DictReader(f)]


def write_outputs(out: str, rows: Sequence[dict[str, Any]], baselines: dict[str, Any]) -> None:
    os.makedirs(out, exist_ok=True)
    write_csv(os.path.join(out, "curves.csv"), rows)
    write_csv(os.path.join(out, "table.csv"), summary(rows))
    with open(os.path.join(out, "table.md"), "w") as f:
        f.write(table_markdown(rows, baselines))
    plot(rows, baselines, os.path.join(out, "learning_curves.png"))


# ------------------------------------------------------------------------- command line
def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog=PROG, description="Learning curves (median MuJoCo torque ratio to pinv on validation "
                                             "seeds against env steps) of the curves' runs; figure and table.")
    p.add_argument("--runs", default=DEFAULT_RUNS, help=f"where the runs are (RUNS/ALGO/NAME_sSEED; default {DEFAULT_RUNS})")
    p.add_argument("--mode", choices=tuple(CURVE_SETS), default="card",
                   help="the curves: the card mode's (CURVES) or the path action mode's (PATH_CURVES; default out "
                        "results/learning_curves_path, with the mpc-path line)")
    p.add_argument("--out", default=None, help=f"output folder (default {DEFAULT_OUT}; --mode path: "
                                                f"{CURVE_SETS['path'][1]})")
    p.add_argument("--train", action="store_true", help="train the missing runs first (hours on 2 cores)")
    p.add_argument("--commands", action="store_true", help="print the training commands still to run, and exit")
    p.add_argument("--plot-only", action="store_true", help="redraw from OUT/curves.csv and OUT/baselines.json")
    p.add_argument("--remeasure", action="store_true", help="measure the lines again (else OUT/baselines.json)")
    p.add_argument("--workers", type=int, default=2, help="processes measuring the lines (default 2)")
    return p


def main(argv: list[str] | None = None) -> int:
    single_threaded()
    parser = build_parser()
    args = parser.parse_args(argv)


    if args.workers < 1:
        return refuse(PROG, f"--workers must be at least 1, got {args.workers}")
    curves, default_out = CURVE_SETS[args.mode]
    args.out = args.out or default_out
    lines = BASELINES + (PATH_BASELINES if args.mode == "path" else ())
    profiles = os.path.join(DEFAULT_OUT, "optimal_profiles")  # the optimum's lines, one profile set for both modes
    baselines_file = os.path.join(args.out, "baselines.json")
    if args.plot_only:
        try:
            rows = read_csv(os.path.join(args.out, "curves.csv"))
            with open(baselines_file) as f:
                baselines = json.load(f)
        except (FileNotFoundError, ValueError) as err:
            return refuse(PROG, str(err))
        write_outputs(args.out, rows, baselines)
        print(f"redrew {args.out}")
        return 0
    todo = [cmd for curve in curves for seed in curve.seeds for cmd in train_commands(args.runs, curve, seed)]
    if args.commands:
        print("\n".join(shlex.join(cmd) for cmd in todo) or "every run is trained")
        return 0
    if todo and not args.train:
        return refuse(PROG, f"{len(todo)} training command(s) to run first (--train runs them; --commands lists them), "
                    f"e.g. {shlex.join(todo[0])}")
    for cmd in todo:
        print("+", shlex.join(cmd), flush=True)
        subprocess.run(cmd, check=True)
    try:
        rows = curve_rows(args.runs, curves)
        seeds = eval_seeds(args.runs, curves)
    except (FileNotFoundError, ValueError) as err:
        return refuse(PROG, str(err))
    baselines = None
    if os.path.isfile(baselines_file) and not args.remeasure:
        with open(baselines_file) as f:
            baselines = json.load(f)
        if baselines.get("seeds") != seeds or not {label for label, _ in lines} <= set(baselines.get("lines", {})):
            baselines = None
    if baselines is None:
        baselines = measure_baselines(seeds, profiles, args.workers, lines)
        os.makedirs(args.out, exist_ok=True)
        with open(baselines_file, "w") as f:
            json.dump(baselines, f, indent=1)
    write_outputs(args.out, rows, baselines)
    print(open(os.path.join(args.out, "table.md")).read())
    return 0


if __name__ == "__main__":
    sys.exit(main())
