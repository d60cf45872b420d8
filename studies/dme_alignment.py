"""Where the DME law helps, and whether alignment pays: ``python -m studies.dme_alignment``.

Two figures (and their data as CSV) in ``results/dme/``:

* ``dme_ratio_vs_deviation.png``: per task, the torque ratio to pinv of the shipped
  ``dme`` and ``dme-hold`` against the DME axis's initial deviation from the direction of
  hand motion, on the scoreboard's evaluation tasks (seeds 1000–1099). This only
  *reports* on evaluation seeds: both settings are fixed beforehand, chosen on validation
  seeds by ``python -m studies.dme_sweep``.
* ``prealigned_starts.png``: the reference task started from other configurations of the
  same self-motion family, the arm poses with the same hand position (hence the same
  hand start, target and straight line), under pinv (no null motion at all): torque
  relative to the paper's start against the initial deviation. If pre-aligned starts
  cost less, alignment itself pays; the lines mark what ``dme`` and ``dme-hold`` reach
  on-line from the paper's start.

The family is parametrised by the absolute angle ψ of link 3: the wrist is at
p − l₃(cos ψ, sin ψ), and the two-link inverse kinematics gives two elbows per ψ.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
from typing import Any, Sequence

os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
from scipy import stats  # noqa: E402
from tqdm import tqdm  # noqa: E402

import envs  # noqa: E402,F401  (registers SpaceManipulator-v0)
from envs import metrics  # noqa: E402
from envs.tasks import planar_forward_kinematics  # noqa: E402
from envs.seeds import SCOREBOARD_SEEDS, parse_seeds  # noqa: E402
from policies import DMEExpert, DMEHold, PseudoInverse, unwrap  # noqa: E402
from studies.dme_sweep import EpisodeStats, run_task  # noqa: E402

PROG = "python -m studies.dme_alignment"
DEFAULT_OUT = os.path.join("results", "dme")
DEFAULT_SEEDS = f"{SCOREBOARD_SEEDS.start}-{SCOREBOARD_SEEDS.stop - 1}"
DEFAULT_STARTS = 72
EVAL_FIGURE, EVAL_CSV = "dme_ratio_vs_deviation.png", "dme_ratio_vs_deviation.csv"
START_FIGURE, START_CSV = "prealigned_starts.png", "prealigned_starts.csv"
DPI = 110


# --------------------------------------------------------------------- the self-motion family
def self_motion_family(q0: np.ndarray, mount: np.ndarray, link_lengths: np.ndarray,
                       count: int) -> list[tuple[float, int, np.ndarray]]:
    """Joint angles [3, rad] with the same hand position as ``q0`` (base at rest, attitude 0).

    ``count`` link-3 angles ψ evenly over a turn, starting at q0's own; for each, the
    elbow solutions of the two-link arm that exist. Returns (ψ [rad], elbow sign ±1, q).
    """
    l1, l2, l3 = (float(v) for v in link_lengths)
    hand = planar_forward_kinematics(q0, mount, link_lengths) - mount
    psi0 = float(np.sum(q0))
    family = []
    for psi in psi0 + np.linspace(0.0, 2.0 * np.pi, count, endpoint=False):
        wx, wy = hand - l3 * np.array([math.cos(psi), math.sin(psi)])
        cos_q2 = (wx * wx + wy * wy - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
        if abs(cos_q2) > 1.0:
            continue
        for elbow in (1, -1):
            q2 = elbow * math.acos(cos_q2)
            q1 = math.atan2(wy, wx) - math.atan2(l2 * math.sin(q2), l1 + l2 * math.cos(q2))
            q = np.array([q1, q2, psi - q1 - q2])
            family.append((float(_wrap(psi)), elbow, (q + np.pi) % (2.0 * np.pi) - np.pi))
    return family


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def prealigned_starts(count: int = DEFAULT_STARTS,
                      progress: bool = True) -> tuple[list[dict[str, Any]], dict[str, EpisodeStats]]:
    """pinv on the reference task from every start of the family; rows and the reference runs."""
    env = gym.make("SpaceManipulator-v0", task="reference")
    try:
        env.reset()
        base = unwrap(env)
        task, lengths = base.task, base.params.link_lengths
        mount = task.start - planar_forward_kinematics(task.q0, np.zeros(2), lengths)
        reference = {name: run_task(env, policy) for name, policy in
                     (("pinv", PseudoInverse()), ("dme", DMEExpert()), ("dme-hold", DMEHold()))}
        rows = []
        for psi, elbow, q in tqdm(self_motion_family(task.q0, mount, lengths, count), desc="starts",
                                  disable=not progress):
            if not np.allclose(planar_forward_kinematics(q, mount, lengths), task.start, atol=1e-9):
                raise AssertionError(f"inverse kinematics missed the hand start for ψ = {psi}")
            try:
                run = run_task(env, PseudoInverse(), options={"q0": q, "target": task.target})
            except ValueError as err:  # a start the env refuses (should not happen: same line)
                print(f"{PROG}: warning: ψ = {math.degrees(psi):.0f}° skipped: {err}", file=sys.stderr)
                continue
            rows.append({"psi_deg": math.degrees(psi), "elbow": elbow, "q1": q[0], "q2": q[1], "q3": q[2],
                         "initial_deviation_deg": math.degrees(run.initial_deviation), "success": run.success,
                         "torque": run.torque, "ratio_to_reference_start": run.torque / reference["pinv"].torque,
                         "base_turn_deg": math.degrees(run.base_turn)})
    finally:
        env.close()
    return rows, reference


def plot_prealigned(rows: Sequence[dict[str, Any]], reference: dict[str, EpisodeStats], path: str) -> str:
    """pinv torque ratio to the paper's start against the initial deviation, per elbow branch."""
    fig, ax = _figure()
    ref_dev = math.degrees(reference["pinv"].initial_deviation)
    for elbow, marker, color in ((1, "o", "C0"), (-1, "s", "C1")):
        ok = [r for r in rows if r["elbow"] == elbow and r["success"]]
        failed = [r for r in rows if r["elbow"] == elbow and not r["success"]]
        name = "elbow up (q2 > 0)" if elbow > 0 else "elbow down (q2 < 0, as the paper's start)"
        ax.plot([r["initial_deviation_deg"] for r in ok], [r["ratio_to_reference_start"] for r in ok], marker,
                color=color, ms=5, alpha=0.8, ls="none", label=f"pinv from a start of the family, {name}")
        if failed:
            ax.plot([r["initial_deviation_deg"] for r in failed], [0.02] * len(failed), "x", color=color, ms=6,
                    ls="none", label=f"failed from that start ({len(failed)})", transform=ax.get_xaxis_transform())
    ax.plot([ref_dev], [1.0], "*", color="gold", mec="k", ms=16, ls="none", zorder=5,
            label=f"the paper's start, pinv ({reference['pinv'].torque:.1f} N·m·s)")
    for name, style in (("dme", "--"), ("dme-hold", ":")):
        run = reference[name]
        if run.success:
            ax.axhline(run.torque / reference["pinv"].torque, color="k", ls=style, lw=1.2,
                       label=f"{name} from the paper's start (on-line null motion): "
                             f"{run.torque / reference['pinv'].torque:.3f}")
    ax.axhline(1.0, color="0.6", lw=0.8)
    ax.set_xlim(0.0, 90.0)
    ax.set_xticks(np.arange(0, 91, 15))
    ax.set_xlabel("initial deviation of the DME major axis from the direction of hand motion [deg]")
    ax.set_ylabel("pinv torque / pinv torque from the paper's start")
    ax.set_title("Reference task from pre-aligned starts: same hand start, target and line")
    ax.legend(fontsize=8, loc="lower right")
    return _save(fig, path)


# ---------------------------------------------------------------------- evaluation tasks
def evaluation_tasks(seeds: Sequence[int], progress: bool = True) -> list[dict[str, Any]]:
    """pinv, dme and dme-hold (shipped settings) on random tasks ``seeds``; one row per task."""
    env = gym.make("SpaceManipulator-v0", task="random")
    policies = {"pinv": PseudoInverse(), "dme": DMEExpert(), "dme-hold": DMEHold()}
    rows = []
    try:
        for seed in tqdm(seeds, desc="tasks", disable=not progress):
            runs = {name: run_task(env, policy, seed) for name, policy in policies.items()}
            row: dict[str, Any] = {"seed": seed, "initial_deviation_deg": math.degrees(runs["pinv"].initial_deviation),
                                   "pinv_base_turn_deg": math.degrees(runs["pinv"].base_turn)}
            for name, run in runs.items():
                row[f"{name}_success"] = run.success
                row[f"{name}_torque"] = run.torque
                row[f"{name}_final_deviation_deg"] = math.degrees(run.final_deviation)
                if name != "pinv":
                    row[f"{name}_ratio"] = math.nan  # filled below, on the tasks both solve
            rows.append(row)
    finally:
        env.close()
    for name in (n for n in policies if n != "pinv"):
        mine, pinv = _torques(rows, name), _torques(rows, "pinv")
        paired = [row for row, keep in zip(rows, metrics.paired_tasks(mine, pinv)) if keep]
        for row, ratio in zip(paired, metrics.paired_ratios(mine, pinv)):
            row[f"{name}_ratio"] = float(ratio)
    return rows


def _torques(rows: Sequence[dict[str, Any]], name: str) -> np.ndarray:
    """``name``'s episode torque [N·m·s] per row → [R], NaN where it failed."""
    return np.array([r[f"{name}_torque"] if r[f"{name}_success"] else math.nan for r in rows])


def ratio_summary(rows: Sequence[dict[str, Any]], name: str) -> dict[str, float]:
    """Median ratio to pinv over the tasks both solve, tasks below 1, Spearman ρ against the initial deviation,
    for ``name``."""
    mine, pinv = _torques(rows, name), _torques(rows, "pinv")
    dev = np.array([r["initial_deviation_deg"] for r in rows])[metrics.paired_tasks(mine, pinv)]
    ratio = metrics.paired_ratios(mine, pinv)
    rho = stats.spearmanr(dev, ratio).statistic
    low = ratio[dev < 30.0]
    return {"tasks": len(ratio), "median": metrics.median(ratio), "below_one": int(np.sum(ratio < 1.0)),
            "min": float(ratio.min()), "spearman": float(rho), "low_deviation_tasks": len(low),
            "low_deviation_worse": int(np.sum(low > 1.0))}


def plot_evaluation(rows: Sequence[dict[str, Any]], path: str) -> str:
    """Ratio to pinv of dme and dme-hold against the initial axis deviation, one point per task."""
    from matplotlib.ticker import NullFormatter

    fig, ax = _figure()
    seeds = [r["seed"] for r in rows]
    for name, marker, color in (("dme", "o", "C1"), ("dme-hold", "^", "C2")):
        s = ratio_summary(rows, name)
        ax.plot([r["initial_deviation_deg"] for r in rows], [r[f"{name}_ratio"] for r in rows], marker,
                color=color, ms=5, alpha=0.75, ls="none",
                label=f"{name}: median {s['median']:.3f}, {s['below_one']}/{s['tasks']} below 1, "
                      f"Spearman ρ = {s['spearman']:.2f}")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xlim(0.0, 90.0)
    ax.set_xticks(np.arange(0, 91, 15))
    ax.set_yscale("log")
    ratios = [r[f"{n}_ratio"] for r in rows for n in ("dme", "dme-hold") if math.isfinite(r[f"{n}_ratio"])]
    ticks = [t for t in (0.3, 0.5, 0.7, 1.0, 1.5, 2.0, 3.0, 5.0, 10.0, 30.0, 100.0)
             if min(ratios) / 1.5 <= t <= max(ratios) * 1.5]  # log axis, plain numbers
    ax.set_yticks(ticks, [f"{t:g}" for t in ticks])
    ax.yaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("initial deviation of the DME major axis from the direction of hand motion [deg]")
    ax.set_ylabel("torque / pinv torque (log scale)")
    ax.set_title(f"Shipped dme and dme-hold on evaluation tasks {min(seeds)}–{max(seeds)} (reported, not tuned on)")
    ax.legend(fontsize=8)
    return _save(fig, path)


# ------------------------------------------------------------------------------- output
def _figure():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, 5.2), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ax.grid(True, alpha=0.3)
    return fig, ax


def _save(fig, path: str) -> str:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path)
    return path


def write_csv(path: str, rows: Sequence[dict[str, Any]]) -> None:
    """``rows`` as CSV (floats to 6 significant digits, NaN empty)."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        for row in rows:
            writer.writerow({k: ("" if isinstance(v, float) and math.isnan(v) else
                                 f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    parser.add_argument("--part", choices=("evaluation", "prealigned", "both"), default="both",
                        help="which figure to make (default both)")
    parser.add_argument("--seeds", default=DEFAULT_SEEDS, help=f"random tasks to report on (default {DEFAULT_SEEDS})")
    parser.add_argument("--starts", type=int, default=DEFAULT_STARTS,
                        help=f"link-3 angles ψ sampled over a turn (default {DEFAULT_STARTS})")
    parser.add_argument("--out", default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    try:
        seeds = parse_seeds(args.seeds)
    except ValueError as err:
        parser.error(str(err))
    if len(seeds) < 3:
        parser.error("--seeds needs at least 3 tasks (a rank correlation of fewer says nothing)")
    if args.starts < 2:
        parser.error(f"--starts must be at least 2, got {args.starts}")
    if args.part in ("evaluation", "both"):
        rows = evaluation_tasks(seeds, progress=not args.quiet)
        write_csv(os.path.join(args.out, EVAL_CSV), rows)
        figure = plot_evaluation(rows, os.path.join(args.out, EVAL_FIGURE))
        for name in ("dme", "dme-hold"):
            s = ratio_summary(rows, name)
            print(f"{name}: median ratio {s['median']:.4f} over {s['tasks']} tasks, {s['below_one']} below 1, "
                  f"min {s['min']:.3f}, Spearman ρ(initial deviation, ratio) = {s['spearman']:.3f}; "
                  f"initial deviation < 30°: {s['low_deviation_worse']}/{s['low_deviation_tasks']} worse than pinv")
        print(f"wrote {figure}")
    if args.part in ("prealigned", "both"):
        rows, reference = prealigned_starts(args.starts, progress=not args.quiet)
        write_csv(os.path.join(args.out, START_CSV), rows)
        figure = plot_prealigned(rows, reference, os.path.join(args.out, START_FIGURE))
        ok = [r for r in rows if r["success"]]
        best = min(ok, key=lambda r: r["ratio_to_reference_start"])
        most_aligned = min(ok, key=lambda r: r["initial_deviation_deg"])
        print(f"paper's start: deviation {math.degrees(reference['pinv'].initial_deviation):.1f}°, "
              f"pinv {reference['pinv'].torque:.2f} N·m·s; dme {reference['dme'].torque:.2f}, "
              f"dme-hold {reference['dme-hold'].torque:.2f}")
        print(f"{len(ok)}/{len(rows)} starts solved; cheapest start: ratio {best['ratio_to_reference_start']:.3f} at "
              f"deviation {best['initial_deviation_deg']:.1f}°; most aligned start "
              f"({most_aligned['initial_deviation_deg']:.1f}°): ratio {most_aligned['ratio_to_reference_start']:.3f}")
        print(f"wrote {figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
