"""Sweep the DME law's gain × μ on the reference task and validation seeds: ``python -m studies.dme_sweep``.

Eq. 22 with the damped inverse of the rank-one H̃ = H(I − J*⁺J*) (eq. 23) is

    ν = n · s/(s² + μ²) · (−gain·δ − h·J*⁺v_d),

with n the unit null vector, s = |h·n| the singular value of H̃ (axis turn per unit null
motion [rad/rad]) and δ the signed axis deviation. The undamped law (μ = 0) has 1/s in
place of s/(s² + μ²), so the damping keeps the fraction s²/(s² + μ²) of it. A μ well
above the s of the visited states switches the law off whatever the gain.

For every (gain, μ) of the grid, gain 0 being ``dme-hold`` (the compensation term
−h·J*⁺v_d alone), this runs the reference task and the validation tasks (seeds 0–999
only; default 0–19) and writes one CSV row per setting and task set:

| column              | meaning                                                                     |
|---------------------|-----------------------------------------------------------------------------|
| median_ratio        | median over tasks pinv solves of τ/τ_pinv, a failed episode counting as ∞    |
| p10_ratio, best_ratio | 10th percentile and minimum of the same ratios                            |
| successes, tasks    | successful episodes, tasks pinv solves                                       |
| final_deviation_deg | median over tasks of the DME axis deviation at the end [deg]                |
| mean_deviation_deg  | median over tasks of the episode-mean deviation [deg]                       |
| mean_abs_nu         | mean of ‖ν‖ over all agent steps [rad/s]                                    |
| median_s            | median of s over all visited states [rad/rad]                               |
| kept_fraction       | s²/(s² + μ²) at median_s: the fraction of the undamped law kept             |
| chosen              | the shipped setting of its policy (see :func:`choose`)                      |

and a heatmap of the median ratio (log colour scale on each side of 1) and the final
deviation (cells that keep less than ``--min-kept`` of the law hatched, the chosen settings
framed); ``--plot-only`` redraws it from the CSV without running the sweep.

The rule that picks the shipped settings (:func:`choose`), on the validation rows only:
among the settings that solve every task pinv solves and keep at least half of the law
(kept_fraction ≥ 0.5), the lowest median ratio; separately for ``dme`` (gain > 0) and
``dme-hold`` (gain 0). Evaluation seeds (1000–9999) are refused.

Examples::

    python -m studies.dme_sweep                      # the recorded study, ~5 min on one core
    python -m studies.dme_sweep --seeds 0-3 --gains 0,0.01 --dampings 0.05,1 --out /tmp/sweep
    python -m studies.dme_sweep --plot-only          # redraw results/dme/dme_sweep.png from its CSV
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Sequence

os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

import envs  # noqa: E402,F401  (registers SpaceManipulator-v0)
from envs import dme, metrics  # noqa: E402
from envs.cli import OneLineParser  # noqa: E402
from envs.seeds import VALIDATION_SEEDS, parse_seeds  # noqa: E402
from policies import DMEExpert, DMEHold, Policy, PseudoInverse, unwrap  # noqa: E402
from policies.base import rollout  # noqa: E402

if TYPE_CHECKING:  # matplotlib is imported only when drawing
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

PROG = "python -m studies.dme_sweep"
DEFAULT_OUT = os.path.join("results", "dme")
DEFAULT_SEEDS = "0-19"
DEFAULT_GAINS = (0.0, 0.003, 0.01, 0.03, 0.1, 0.3)  # [1/s]; 0 is dme-hold
DEFAULT_DAMPINGS = (0.01, 0.03, 0.1, 0.3, 1.0)  # μ [rad/rad]
MIN_KEPT = 0.5
CSV_FILE = "dme_sweep.csv"
FIGURE_FILE = "dme_sweep.png"
COLUMNS = ("task_set", "policy", "gain", "h_damping", "tasks", "successes", "median_ratio", "p10_ratio",
           "best_ratio", "final_deviation_deg", "mean_deviation_deg", "mean_abs_nu", "median_s",
           "kept_fraction", "chosen")


@dataclass(frozen=True)
class EpisodeStats:
    """What one episode of one policy measured.

    Attributes:
        success: the env's ``info["success"]``.
        torque: ``info["episode_torque"]`` ∫Σ|τ|dt [N·m·s].
        initial_deviation: DME axis deviation from the motion direction at t = 0 [rad].
        final_deviation: the same at the end [rad] (NaN if the episode diverged).
        mean_deviation: episode mean of the deviation [rad].
        base_turn: base attitude change over the episode [rad].
        nu_norms: [steps] ‖ν‖ of every agent step [rad/s].
        s_values: [steps] singular value s of H̃ after every step [rad/rad].
    """

    success: bool
    torque: float
    initial_deviation: float
    final_deviation: float
    mean_deviation: float
    base_turn: float
    nu_norms: np.ndarray
    s_values: np.ndarray


def axis_turn_per_null_motion(env: gym.Env, probe: DMEHold) -> float:
    """s = σ(H̃) [rad/rad] at the env's current state (H̃ has rank one, eq. 23)."""
    probe.reset(env)
    return float(np.linalg.norm(probe.h_tilde(), 2))


def run_task(env: gym.Env, policy: Policy, seed: int | None = None,
             options: dict[str, Any] | None = None) -> EpisodeStats:
    """One episode of ``policy`` on the task ``env.reset(seed=seed, options=options)`` draws."""
    env.reset(seed=seed, options=options)
    base = unwrap(env)
    task = base.task
    initial = dme.axis_deviation(base.axis_sensitivity().axis.alpha, task.direction)
    probe = DMEHold()  # reads H̃ only; H̃ depends on neither gain nor μ
    nu_norms: list[float] = []
    s_values: list[float] = []

    def on_step(info: dict[str, Any]) -> None:
        nu_norms.append(float(np.linalg.norm(info["nu"])))
        if not info["diverged"]:
            s_values.append(axis_turn_per_null_motion(env, probe))

    info = rollout(env, policy, {"q0": task.q0, "target": task.target}, on_step=on_step)
    return EpisodeStats(success=bool(info["success"]), torque=float(info["episode_torque"]),
                        initial_deviation=float(initial), final_deviation=float(info["dme_deviation"]),
                        mean_deviation=float(info["mean_dme_deviation"]),
                        base_turn=float(info["base_attitude_change"]),
                        nu_norms=np.asarray(nu_norms), s_values=np.asarray(s_values))


def build_policy(gain: float, h_damping: float) -> Policy:
    """``dme-hold`` for gain 0, else ``dme`` with these settings."""
    return DMEHold(h_damping=h_damping) if gain == 0.0 else DMEExpert(gain=gain, h_damping=h_damping)


def summarize(stats: Sequence[EpisodeStats], baseline: Sequence[EpisodeStats],
              h_damping: float | None) -> dict[str, Any]:
    """One CSV row's numbers from a setting's episodes and pinv's on the same tasks.

    Tasks pinv fails are left out; a failed episode of the setting counts as ratio ∞ (``envs.metrics``'
    ``"worst"`` rule). ``h_damping`` None (pinv itself) leaves kept_fraction empty.
    """
    mine, base = (np.array([e.torque if e.success else math.nan for e in episodes]) for episodes in (stats, baseline))
    # failed="worst": the sweep picks settings, and a setting must not win by failing tasks.
    paired = metrics.paired_tasks(mine, base, failed="worst")
    ratios = metrics.paired_ratios(mine, base, failed="worst")
    kept = [s for s, keep in zip(stats, paired) if keep]
    s_all = np.concatenate([s.s_values for s in kept]) if kept else np.array([])
    median_s = float(np.median(s_all)) if len(s_all) else math.nan
    row = {
        "tasks": len(ratios), "successes": metrics.summarize(ratios).solved,
        "median_ratio": _or_nan(metrics.median(ratios)),
        "p10_ratio": float(np.percentile(ratios, 10)) if len(ratios) else math.nan,
        "best_ratio": float(np.min(ratios)) if len(ratios) else math.nan,
        "final_deviation_deg": _nan_median_deg([s.final_deviation for s in kept]),
        "mean_deviation_deg": _nan_median_deg([s.mean_deviation for s in kept]),
        "mean_abs_nu": float(np.mean(np.concatenate([s.nu_norms for s in kept]))) if kept else math.nan,
        "median_s": median_s,
        "kept_fraction": (median_s**2 / (median_s**2 + h_damping**2)) if h_damping is not None else math.nan,
    }
    return row


def _or_nan(value: float | None) -> float:
    return math.nan if value is None else value


def _nan_median_deg(values: Sequence[float]) -> float:
    arr = np.asarray(values, dtype=float)
    arr = arr[np.isfinite(arr)]
    return float(np.degrees(np.median(arr))) if len(arr) else math.nan


def sweep(gains: Sequence[float], dampings: Sequence[float], seeds: Sequence[int], min_kept: float = MIN_KEPT,
          progress: bool = True) -> list[dict[str, Any]]:
    """Rows for pinv and every (gain, μ), on the reference task and the random tasks ``seeds``.

    Each row's ``chosen`` marks the settings :func:`choose` picks (with ``min_kept``).
    """
    task_sets = {"reference": ("reference", [None]), "validation": ("random", list(seeds))}
    env_of = {name: gym.make("SpaceManipulator-v0", task=task) for name, (task, _) in task_sets.items()}
    try:
        baseline = {name: [run_task(env_of[name], PseudoInverse(), seed) for seed in task_seeds]
                    for name, (_, task_seeds) in task_sets.items()}
        rows = [{"task_set": name, "policy": "pinv", "gain": math.nan, "h_damping": math.nan,
                 **summarize(baseline[name], baseline[name], None)} for name in task_sets]
        grid = [(g, m) for g in gains for m in dampings]
        for gain, mu in tqdm(grid, desc="gain × μ", disable=not progress):
            for name, (_, task_seeds) in task_sets.items():
                policy = build_policy(gain, mu)
                stats = [run_task(env_of[name], policy, seed) for seed in task_seeds]
                rows.append({"task_set": name, "policy": policy.name, "gain": gain, "h_damping": mu,
                             **summarize(stats, baseline[name], mu)})
    finally:
        for env in env_of.values():
            env.close()
    mark_chosen(rows, min_kept)
    return rows


def mark_chosen(rows: Sequence[dict[str, Any]], min_kept: float = MIN_KEPT) -> None:
    """Set each row's ``chosen``: whether it is the setting :func:`choose` picks for its policy."""
    picks = {policy: choose(rows, policy, min_kept=min_kept) for policy in ("dme", "dme-hold")}
    for row in rows:
        row["chosen"] = picks.get(row["policy"]) == (row["gain"], row["h_damping"])


def choose(rows: Sequence[dict[str, Any]], policy: str, task_set: str = "validation",
           min_kept: float = MIN_KEPT) -> tuple[float, float] | None:
    """(gain, μ) of ``policy`` by the stated rule, or None if no setting qualifies.

    On ``task_set`` rows: solve every task pinv solves, keep_fraction ≥ ``min_kept``; of
    those the lowest median ratio (ties: the larger μ, then the smaller gain).
    """
    eligible = [r for r in rows if r["task_set"] == task_set and r["policy"] == policy
                and r["successes"] == r["tasks"] and r["kept_fraction"] >= min_kept]
    if not eligible:
        return None
    best = min(eligible, key=lambda r: (r["median_ratio"], -r["h_damping"], r["gain"]))
    return best["gain"], best["h_damping"]


def write_csv(path: str, rows: Sequence[dict[str, Any]]) -> None:
    """``rows`` as CSV with :data:`COLUMNS` (floats to 6 significant digits, NaN empty)."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _cell(row[k]) for k in COLUMNS})


def _cell(value: Any) -> Any:
    if isinstance(value, float):
        return "" if math.isnan(value) else ("inf" if math.isinf(value) else f"{value:.6g}")
    return value


def read_csv(path: str) -> list[dict[str, Any]]:
    """The rows :func:`write_csv` wrote to ``path``, typed as :func:`sweep` returns them."""
    with open(path, newline="") as f:
        return [{k: _parse_cell(k, v) for k, v in row.items()} for row in csv.DictReader(f)]


def _parse_cell(column: str, text: str) -> Any:
    """One CSV cell back: names as str, counts as int, ``chosen`` as bool, other numbers as
    float (empty: NaN, ``inf``: ∞)."""
    if column in ("task_set", "policy"):
        return text
    if column in ("tasks", "successes"):
        return int(text)
    if column == "chosen":
        return text == "True"
    return float(text) if text else math.nan


#: The ratio colour scale holds at least ±25 % of pinv (0.8–1.25), widened to the data's min and max.
RATIO_SPAN = (0.8, 1.25)
#: Colour-bar ticks of the ratio, most wanted first; one closer than ``TICK_GAP`` of the bar to a kept one is dropped.
RATIO_TICKS = (1.0, 10.0, 100.0, 1000.0, 0.8, 0.9, 2.0, 5.0, 20.0, 50.0, 200.0, 500.0, 0.5, 0.6, 0.7, 1.5, 3.0,
               0.95, 1.1, 1.2)
TICK_GAP = 0.04


def ratio_norm(values: np.ndarray) -> Normalize:
    """Colour norm of the torque ratios τ/τ_pinv: logarithmic on each side of 1, with 1 in the
    middle, spanning :data:`RATIO_SPAN` widened to min..max of the finite ``values``.

    Below 1 it is ``log v / |log vmin|``, above 1 ``log v / log vmax`` (then scaled to 0..1),
    so vmin, 1, vmax map to 0, ½, 1 and equal factors on one side to equal steps of colour.
    """
    from matplotlib import colors

    finite = values[np.isfinite(values) & (values > 0)]
    lo = min(float(finite.min()), RATIO_SPAN[0]) if len(finite) else RATIO_SPAN[0]
    hi = max(float(finite.max()), RATIO_SPAN[1]) if len(finite) else RATIO_SPAN[1]
    low, high = -math.log(lo), math.log(hi)

    def forward(v: np.ndarray) -> np.ndarray:
        v = np.asarray(v, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):  # the colour bar probes 0: log 0 = −∞ is right
            return np.log(v) / np.where(v < 1.0, low, high)

    def inverse(y: np.ndarray) -> np.ndarray:
        y = np.asarray(y, dtype=float)
        return np.exp(y * np.where(y < 0.0, low, high))

    return colors.FuncNorm((forward, inverse), vmin=lo, vmax=hi)


def ratio_ticks(norm: Normalize) -> list[float]:
    """The :data:`RATIO_TICKS` inside ``norm``'s range, taken in order unless within
    :data:`TICK_GAP` (fraction of the colour bar) of one already taken; sorted."""
    kept: list[float] = []
    for tick in RATIO_TICKS:
        if norm.vmin <= tick <= norm.vmax and all(abs(norm(tick) - norm(k)) >= TICK_GAP for k in kept):
            kept.append(tick)
    return sorted(kept)


def _three_digits(value: float) -> str:
    """``value`` to three significant digits in fixed point (0.888, 1.00, 86.3, 112)."""
    return np.format_float_positional(value, precision=3, unique=False, fractional=False, trim="k").rstrip(".")


def heatmap_figure(rows: Sequence[dict[str, Any]], min_kept: float = MIN_KEPT) -> Figure:
    """2×2 heatmap: median ratio (colour scale :func:`ratio_norm`) and final deviation
    [deg], reference task and validation set; a Matplotlib Figure.

    Each cell's value sits on a box of its own colour, so the hatching (cells that keep less
    than ``min_kept`` of the law) never runs through the digits.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    grid = [r for r in rows if r["policy"] != "pinv"]
    gains = sorted({r["gain"] for r in grid})
    mus = sorted({r["h_damping"] for r in grid})
    fig = Figure(figsize=(12.0, 9.6), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2)
    pinv = {r["task_set"]: r for r in rows if r["policy"] == "pinv"}
    for i, task_set in enumerate(("reference", "validation")):
        cells = {(r["gain"], r["h_damping"]): r for r in grid if r["task_set"] == task_set}
        n_tasks = pinv[task_set]["tasks"]
        what = "reference task" if task_set == "reference" else f"validation set ({n_tasks} tasks, median)"
        for j, (key, label) in enumerate((("median_ratio", "τ / τ_pinv (log scale on each side of 1)"),
                                          ("final_deviation_deg", "final axis deviation [deg]"))):
            ax = axes[i][j]
            values = np.array([[cells[(g, m)][key] for m in mus] for g in gains], dtype=float)
            if key == "median_ratio":
                norm = ratio_norm(values)
                shown = np.where(np.isfinite(values), values, norm.vmax)  # a failed setting (∞) at the top
                image = ax.imshow(shown, cmap="RdBu_r", norm=norm, aspect="auto")
                title = f"{what}: {'' if task_set == 'reference' else 'median '}torque ratio to pinv"
                bar = fig.colorbar(image, ax=ax, label=label, shrink=0.85)
                ticks = ratio_ticks(norm)
                bar.set_ticks(ticks, labels=[f"{t:g}" for t in ticks])
                bar.minorticks_off()
            else:
                shown = values
                image = ax.imshow(values, cmap="viridis", vmin=0.0, vmax=90.0, aspect="auto")
                title = f"{what}: final deviation (pinv {pinv[task_set][key]:.1f}°)"
                fig.colorbar(image, ax=ax, label=label, shrink=0.85)
            for a, g in enumerate(gains):
                for b, m in enumerate(mus):
                    row = cells[(g, m)]
                    value = values[a, b]
                    if not math.isfinite(value):
                        text = "∞" if math.isinf(value) else ""
                    else:
                        text = _three_digits(value) if key == "median_ratio" else f"{value:.0f}°"
                    if row["successes"] < row["tasks"]:
                        text += f"\n{row['successes']}/{row['tasks']} ok"
                    if not row["kept_fraction"] >= min_kept:
                        ax.add_patch(Rectangle((b - 0.5, a - 0.5), 1, 1, fill=False, hatch="//", lw=0,
                                               edgecolor=(0.5, 0.5, 0.5, 0.6)))
                    cell = image.cmap(image.norm(shown[a, b]))
                    dark = 0.299 * cell[0] + 0.587 * cell[1] + 0.114 * cell[2] < 0.5
                    ax.text(b, a, text, ha="center", va="center", fontsize=9, color="w" if dark else "k",
                            bbox=dict(boxstyle="round,pad=0.25", facecolor=cell, edgecolor="none"))
                    if row["chosen"]:
                        ax.add_patch(Rectangle((b - 0.47, a - 0.47), 0.94, 0.94, fill=False, lw=2.5, edgecolor="k"))
            ax.set_xticks(range(len(mus)), [f"{m:g}" for m in mus])
            ax.set_yticks(range(len(gains)), [f"{g:g}" + (" (hold)" if g == 0 else "") for g in gains])
            ax.set_xlabel("μ (h_damping) [rad/rad]")
            ax.set_ylabel("gain [1/s]")
            ax.set_title(title, fontsize=10)
    fig.suptitle(f"DME law, gain × μ (gain 0: dme-hold). Hatched: keeps < {min_kept:.0%} of the law, "
                 "s²/(s²+μ²) at the median visited state of the panel's tasks.\n"
                 "Framed: the shipped dme and dme-hold settings, chosen on the validation set (see the README's rule)",
                 fontsize=10)
    return fig


def plot_heatmap(rows: Sequence[dict[str, Any]], path: str, min_kept: float = MIN_KEPT) -> str:
    """:func:`heatmap_figure` of ``rows`` saved as a PNG at ``path``."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    heatmap_figure(rows, min_kept).savefig(path)
    return path


def format_table(rows: Sequence[dict[str, Any]]) -> str:
    """Plain-text table of the rows, reference and validation side by side per setting."""
    by_key: dict[tuple, dict[str, dict[str, Any]]] = {}
    for r in rows:
        by_key.setdefault((r["policy"], r["gain"], r["h_damping"]), {})[r["task_set"]] = r
    lines = [f"{'policy':9s} {'gain':>6s} {'μ':>5s} | {'ref ratio':>9s} {'ref dev':>7s} | {'val median':>10s} "
             f"{'ok':>5s} {'val dev':>7s} {'mean|ν|':>8s} {'s_med':>6s} {'kept':>6s}"]
    for (policy, gain, mu), sets in by_key.items():
        ref, val = sets["reference"], sets["validation"]
        star = " *" if val["chosen"] else ""
        lines.append(
            f"{policy:9s} {_fmt(gain, '6.3g')} {_fmt(mu, '5.3g')} | {_fmt(ref['median_ratio'], '9.3f')} "
            f"{_fmt(ref['final_deviation_deg'], '6.1f')}° | {_fmt(val['median_ratio'], '10.3f')} "
            f"{val['successes']:>2d}/{val['tasks']:<2d} {_fmt(val['final_deviation_deg'], '6.1f')}° "
            f"{_fmt(val['mean_abs_nu'], '8.4f')} {_fmt(val['median_s'], '6.3f')} "
            f"{_fmt(val['kept_fraction'], '6.3f')}{star}")
    return "\n".join(lines)


def _fmt(value: float, spec: str) -> str:
    width = int(spec.split(".")[0])
    return f"{'–':>{width}s}" if isinstance(value, float) and math.isnan(value) else format(value, spec)


def _float_list(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    if not values or any(not math.isfinite(v) or v < 0 for v in values):
        raise argparse.ArgumentTypeError(f"expected non-negative finite numbers, got {text!r}")
    return sorted(set(values))


def main(argv: Sequence[str] | None = None) -> int:
    parser = OneLineParser(prog=PROG, description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", default=DEFAULT_SEEDS, help=f"validation seeds, 0–999 (default {DEFAULT_SEEDS})")
    parser.add_argument("--gains", type=_float_list, default=list(DEFAULT_GAINS),
                        help="alignment gains [1/s], 0 = dme-hold (default %(default)s)")
    parser.add_argument("--dampings", type=_float_list, default=list(DEFAULT_DAMPINGS),
                        help="μ of the damped inverse of H̃, positive (default %(default)s)")
    parser.add_argument("--min-kept", type=float, default=MIN_KEPT,
                        help="the rule's least fraction s²/(s²+μ²) of the law kept (default %(default)s)")
    parser.add_argument("--out", default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--plot-only", action="store_true",
                        help=f"redraw OUT/{FIGURE_FILE} from OUT/{CSV_FILE} without running the sweep "
                             "(--seeds, --gains and --dampings are then ignored)")
    args = parser.parse_args(argv)
    try:
        seeds = parse_seeds(args.seeds)
    except ValueError as err:
        parser.error(str(err))
    outside = [s for s in seeds if s not in VALIDATION_SEEDS]
    if not seeds or outside:
        parser.error(f"--seeds must be validation seeds {VALIDATION_SEEDS.start}–{VALIDATION_SEEDS.stop - 1}"
                     + (f"; got {outside[0]}" if outside else ""))
    if 0.0 in args.dampings:
        parser.error("--dampings must be positive (μ = 0 is the undamped inverse, unbounded where s → 0)")
    csv_path = os.path.join(args.out, CSV_FILE)
    if args.plot_only:
        if not os.path.isfile(csv_path):
            parser.error(f"--plot-only needs {csv_path}; run the sweep first")
        rows = read_csv(csv_path)
        mark_chosen(rows, args.min_kept)
    else:
        rows = sweep(args.gains, args.dampings, seeds, args.min_kept, progress=not args.quiet)
        write_csv(csv_path, rows)
    figure = plot_heatmap(rows, os.path.join(args.out, FIGURE_FILE), args.min_kept)
    print(format_table(rows))
    for policy in ("dme", "dme-hold"):
        pick = choose(rows, policy, min_kept=args.min_kept)
        print(f"chosen {policy}: " + ("no setting qualifies" if pick is None else f"gain {pick[0]:g}, μ {pick[1]:g}"))
    print(f"wrote {figure}" if args.plot_only else f"wrote {csv_path} and {figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
