"""The paper's figures (§4, Figs. 2–9) for several policies on one task, as PNGs.

Every function takes ``{label: EpisodeResult}`` with traces (``run_episode(...,
record=True)``), draws the policies side by side (or on one axis) and saves one PNG.
Matplotlib's object API with the Agg canvas is used, so no pyplot state or GUI backend
is touched.

| file                     | paper       | content                                           |
|--------------------------|-------------|---------------------------------------------------|
| fig2_motion.png          | Figs. 2, 5  | stick figures in the x–y plane, hand path, line   |
| fig3_joint_angles.png    | Figs. 3, 6  | q1–q3 [deg] vs t                                  |
| fig4_joint_torques.png   | Figs. 4, 7  | τ1–τ3 [N·m] vs t                                  |
| fig8_total_torque.png    | Fig. 8      | accumulated ∫Σ|τᵢ|dt [N·m·s] vs t, one axis       |
| fig9_dme_deviation.png   | Fig. 9      | DME major-axis deviation [deg] vs t, one axis     |
| dme_ellipses.png         | Fig. 1      | DME ellipses at the hand at several instants      |
"""

from __future__ import annotations

import math
import os
from typing import Callable, Mapping, Sequence

import numpy as np
from matplotlib import cm, colors
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse, Polygon

from envs import dme
from evaluate.rollout import EpisodeResult, EpisodeTrace

FIGURE_FILES = {
    "motion": "fig2_motion.png",
    "joint_angles": "fig3_joint_angles.png",
    "joint_torques": "fig4_joint_torques.png",
    "total_torque": "fig8_total_torque.png",
    "dme_deviation": "fig9_dme_deviation.png",
    "dme_ellipses": "dme_ellipses.png",
}
DPI = 110
PANEL_SIZE = (4.6, 4.0)  # inches per side-by-side panel
JOINT_COLORS = ("tab:blue", "tab:green", "tab:orange")  # the MJCF's link colours


def policy_colors(labels: Sequence[str]) -> dict[str, str]:
    """A fixed tab10 colour per policy, in the given order."""
    return {label: f"C{i % 10}" for i, label in enumerate(labels)}


def _trace(result: EpisodeResult) -> EpisodeTrace:
    if result.trace is None:
        raise ValueError("figures need traces: run_episode(..., record=True)")
    return result.trace


def _panels(n: int, sharey: bool = False, sharex: bool = False, max_cols: int = 3,
            size: tuple[float, float] = PANEL_SIZE) -> tuple[Figure, list]:
    cols = 2 if n == 4 else min(n, max_cols)  # 2×2 beats 3+1
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(size[0] * cols, size[1] * rows), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, sharex=sharex, sharey=sharey, squeeze=False).ravel().tolist()
    for ax in axes[n:]:
        ax.set_visible(False)
    return fig, axes[:n]


def _label_bottom(axes: list, text: str) -> None:
    """x label on the bottom panel of each column only (the x axis is shared)."""
    cols = axes[0].get_subplotspec().get_gridspec().ncols
    for i, ax in enumerate(axes):
        if i + cols >= len(axes):  # nothing drawn below it
            ax.set_xlabel(text)
            ax.xaxis.set_tick_params(labelbottom=True)


def _save(fig: Figure, path: str) -> str:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path


def _outcome(result: EpisodeResult) -> str:
    info = result.info
    if info.get("success"):
        return f"τ = {info['episode_torque']:.2f} N·m·s"
    return "failed" + (" (diverged)" if info.get("diverged") else "")


def _snapshot_indices(trace: EpisodeTrace, count: int) -> np.ndarray:
    """``count`` sample indices evenly spaced in time, first and last included."""
    times = np.linspace(trace.t[0], trace.t[-1], count)
    return np.unique([int(np.argmin(np.abs(trace.t - t))) for t in times])


def _draw_robot(ax, trace: EpisodeTrace, k: int, color, alpha: float = 1.0, lw: float = 2.0,
                fill: bool = False) -> None:
    """Base rectangle (its box geom) and arm stick figure (joints 1–3, hand) at sample k."""
    base = trace.base_corners[k]
    if np.all(np.isfinite(base)):
        if fill:
            ax.add_patch(Polygon(base, closed=True, facecolor=color, edgecolor="none", alpha=0.15))
        ax.add_patch(Polygon(base, closed=True, fill=False, edgecolor=color, alpha=alpha, lw=0.9))
        ax.plot(*np.mean(base, axis=0), marker="+", color=color, alpha=alpha, ms=6)
    joints = trace.joints[k]
    ax.plot(joints[:, 0], joints[:, 1], "-", color=color, alpha=alpha, lw=lw, solid_capstyle="round")
    ax.plot(joints[:3, 0], joints[:3, 1], "o", color=color, alpha=alpha, ms=3)


def _draw_task(ax, result: EpisodeResult) -> None:
    """Reference line (dashed, above the stick figures and the hand path that follows it), start, target."""
    ax.plot([result.start[0], result.target[0]], [result.start[1], result.target[1]], "--", color="k", lw=1.3,
            dashes=(4, 3), label="reference line", zorder=4)
    ax.plot(*result.start, "ko", ms=5, mfc="white", label="start", zorder=5)
    ax.plot(*result.target, "*", color="gold", mec="k", ms=13, label="target", zorder=5)


def _limits(points: np.ndarray, pad: float) -> tuple[tuple[float, float], tuple[float, float]]:
    pts = points.reshape(-1, 2)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    lo, hi = pts.min(axis=0) - pad, pts.max(axis=0) + pad
    return (float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1]))


def _robot_limits(traces: Sequence[EpisodeTrace], pad: float = 0.6) -> tuple[tuple[float, float], tuple[float, float]]:
    """x and y limits [m] that hold every robot pose of every trace."""
    return _limits(np.concatenate([np.concatenate([t.joints.reshape(-1, 2), t.base_corners.reshape(-1, 2)])
                                   for t in traces]), pad)


def _map_panels(n: int, xlim: tuple[float, float], ylim: tuple[float, float], width: float = 4.6) -> tuple[Figure, list]:
    """Side-by-side equal-aspect x–y panels, each sized to the data's aspect ratio."""
    aspect = (ylim[1] - ylim[0]) / max(xlim[1] - xlim[0], 1e-9)
    # ~85 % of the width is axes (the rest: labels, colour bar); add room for the title.
    height = min(max(0.85 * width * aspect, 1.8), 7.0) + 0.9
    fig, axes = _panels(n, sharex=True, sharey=True, size=(width, height))
    for ax in axes:
        ax.set_xlim(*xlim)
        ax.set_ylim(*ylim)
        ax.set_aspect("equal", adjustable="box")
        ax.grid(True, alpha=0.3)
    _label_bottom(axes, "x [m]")
    axes[0].set_ylabel("y [m]")
    return fig, axes


def plot_motion(results: Mapping[str, EpisodeResult], path: str, snapshots: int = 11) -> str:
    """Figs. 2/5: stick figures at ``snapshots`` instants (colour = time), hand path, line, target."""
    traces = [_trace(r) for r in results.values()]
    fig, axes = _map_panels(len(results), *_robot_limits(traces))
    cmap = colors.LinearSegmentedColormap.from_list("time", ["#9ecae1", "#08306b"])
    norm = colors.Normalize(0.0, max(float(t.t[-1]) for t in traces))
    for ax, (label, result) in zip(axes, results.items()):
        trace = _trace(result)
        picks = _snapshot_indices(trace, snapshots)
        for k in picks:
            _draw_robot(ax, trace, k, cmap(norm(trace.t[k])), alpha=0.9, lw=1.8, fill=k in (picks[0], picks[-1]))
        _draw_task(ax, result)
        # wider than the dashed reference line drawn over it, so both show where they coincide
        ax.plot(trace.hand[:, 0], trace.hand[:, 1], "-", color="crimson", lw=3.0, label="hand path", zorder=3)
        ax.set_title(f"{label}: {_outcome(result)}")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=len(labels), fontsize=9, frameon=False)
    fig.colorbar(cm.ScalarMappable(norm=norm, cmap=cmap), ax=axes, label="t [s] (stick figures)", shrink=0.8)
    fig.suptitle(f"Manipulator motion in the x–y plane (every {traces[0].t[-1] / max(snapshots - 1, 1):.1f} s)")
    return _save(fig, path)


#: A torque more than this many times a panel's 98th-percentile |τ| is a spike (fewer than 2 % of the
#: samples): Fig. 4 clips its axis to the rest of the data and annotates the clipped peak.
SPIKE_FACTOR = 4.0
Y_MARGIN = 0.08  # of the data's range, above and below


def clip_spikes(series: np.ndarray) -> tuple[tuple[float, float], list[tuple[int, int, float]]]:
    """y limits for ``series`` [n×3] and the peaks they clip: ((lo, hi), [(joint, sample, value)]).

    Values beyond :data:`SPIKE_FACTOR` × the 98th percentile of |series| are spikes; the
    limits hold every other value (and 0) with a margin of :data:`Y_MARGIN` of their range
    (±1 if all are 0). Each joint with values outside the limits gives its largest one
    (sample index, value [unit of ``series``]).
    """
    finite = np.isfinite(series)
    magnitudes = np.abs(series[finite])
    if not len(magnitudes):
        return (-1.0, 1.0), []
    spike = SPIKE_FACTOR * float(np.percentile(magnitudes, 98))
    kept = series[finite & (np.abs(series) <= spike) if spike > 0 else finite]
    lo, hi = min(float(kept.min()), 0.0), max(float(kept.max()), 0.0)
    pad = Y_MARGIN * (hi - lo) if hi > lo else 1.0  # all zero: ±1
    lo, hi = lo - pad, hi + pad
    peaks = []
    for i in range(series.shape[1]):
        outside = np.where(finite[:, i], np.maximum(series[:, i] - hi, lo - series[:, i]), -np.inf)
        if outside.max() > 0:
            k = int(np.argmax(np.where(outside > 0, np.abs(series[:, i]), -np.inf)))
            peaks.append((i, k, float(series[k, i])))
    return (lo, hi), peaks


def _annotate_clipped(ax, t: np.ndarray, peaks: Sequence[tuple[int, int, float]], symbol: str, unit: str) -> None:
    """A marker on the clipped edge at each peak's time and, in a box on that side, the peak values."""
    lo, hi = ax.get_ylim()
    lines = []
    for k in sorted({k for _, k, _ in peaks}):
        here = [(i, value) for i, kk, value in peaks if kk == k]
        if any(value > 0 for _, value in here):
            ax.plot(t[k], hi, "^", color="k", ms=7, clip_on=False, zorder=6)
        if any(value < 0 for _, value in here):
            ax.plot(t[k], lo, "v", color="k", ms=7, clip_on=False, zorder=6)
        lines.append(f"t = {t[k]:.1f} s: " + ", ".join(f"{symbol}{i + 1} {value:.1f}" for i, value in here)
                     + f" {unit}")
    top = any(value > 0 for _, _, value in peaks)
    ax.text(0.97, 0.95 if top else 0.05, f"clipped peaks ({'▲' if top else '▼'}):\n" + "\n".join(lines),
            transform=ax.transAxes, ha="right", va="top" if top else "bottom", multialignment="left", fontsize=8,
            zorder=7, bbox=dict(boxstyle="round,pad=0.3", facecolor="white", edgecolor="0.6", alpha=0.9))


def _plot_per_joint(results: Mapping[str, EpisodeResult], path: str, values: Callable[[EpisodeTrace], np.ndarray],
                    symbol: str, unit: str, ylabel: str, title: str, zero_line: bool, own_limits: bool) -> str:
    """One panel per policy, one line per joint of ``values(trace)`` [n×3, ``unit``] against time [s].

    ``own_limits``: each panel gets its own y limits, a spike clipped and annotated
    (:func:`clip_spikes`), and the legend sits below all panels; else the panels share
    one y axis and the legend sits in the first.
    """
    fig, axes = _panels(len(results), sharex=True, sharey=not own_limits, size=(4.6, 3.4))
    for ax, (label, result) in zip(axes, results.items()):
        trace = _trace(result)
        series = values(trace)
        for i in range(3):
            ax.plot(trace.t, series[:, i], color=JOINT_COLORS[i], label=f"{symbol}{i + 1}")
        if zero_line:
            ax.axhline(0.0, color="k", lw=0.6)
        if own_limits:
            limits, peaks = clip_spikes(series)
            ax.set_ylim(*limits)
            if peaks:
                _annotate_clipped(ax, trace.t, peaks, symbol, unit)
        ax.set_title(f"{label}: {_outcome(result)}" if zero_line else label)
        ax.grid(True, alpha=0.3)
    _label_bottom(axes, "t [s]")
    cols = axes[0].get_subplotspec().get_gridspec().ncols
    for ax in axes[::cols] if own_limits else axes[:1]:
        ax.set_ylabel(ylabel)
    if own_limits:
        handles, labels = axes[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="outside lower center", ncols=len(labels), frameon=False)
    else:
        axes[0].legend(fontsize=8)
    fig.suptitle(title + (" (each panel on its own scale)" if own_limits else ""))
    return _save(fig, path)


def plot_joint_angles(results: Mapping[str, EpisodeResult], path: str) -> str:
    """Figs. 3/6: joint angles q1–q3 [deg] vs time [s], one panel per policy."""
    return _plot_per_joint(results, path, lambda tr: np.degrees(tr.q), "q", "deg", "joint angle [deg]",
                           "Joint angles", zero_line=False, own_limits=False)


def plot_joint_torques(results: Mapping[str, EpisodeResult], path: str) -> str:
    """Figs. 4/7: joint torques τ1–τ3 [N·m] (end of each agent step) vs time [s], each panel on
    its own y scale, a short spike (the optimum's first step) clipped and its peak annotated."""
    return _plot_per_joint(results, path, lambda tr: tr.tau, "τ", "N·m", "joint torque [N·m]", "Joint torques",
                           zero_line=True, own_limits=True)


def _single_axis(title: str) -> tuple[Figure, object]:
    fig = Figure(figsize=(6.4, 4.2), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    return fig, ax


#: Line styles and markers cycled over the policies of Figs. 8 and 9, so coinciding curves stay distinguishable.
LINE_STYLES = ("-", "--", "-.", ":", (0, (5, 1, 1, 1)), (0, (3, 1)))
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
OVERLAP_TOLERANCE = 0.01  # curves closer than this fraction of the axis range everywhere "overlap"


def overlapping(curves: Mapping[str, tuple[np.ndarray, np.ndarray]], tolerance: float = OVERLAP_TOLERANCE
                ) -> dict[str, list[str]]:
    """{label: earlier labels whose curve it overlaps}: curves (t [n], y [n]) on the same time
    grid that differ by less than ``tolerance`` × the range of all of them at every sample."""
    values = [y[np.isfinite(y)] for _, y in curves.values()]
    values = [v for v in values if len(v)]
    span = (max(v.max() for v in values) - min(v.min() for v in values)) if values else 0.0
    labels = list(curves)
    out: dict[str, list[str]] = {label: [] for label in labels}
    for i, a in enumerate(labels):
        ta, ya = curves[a]
        for b in labels[:i]:
            tb, yb = curves[b]
            if len(ta) == len(tb) and np.allclose(ta, tb):
                both = np.isfinite(ya) & np.isfinite(yb)
                if both.any() and np.max(np.abs(ya[both] - yb[both])) <= tolerance * max(span, 1e-12):
                    out[a].append(b)
    return out


def _plot_curves(ax, curves: Mapping[str, tuple[np.ndarray, np.ndarray]], legend: Mapping[str, str]) -> None:
    """One curve per policy: its own colour, line style and markers (staggered between
    policies, so curves on top of each other still show each one's markers), and the
    legend naming the earlier curves each one overlaps."""
    palette = policy_colors(list(curves))
    hides = overlapping(curves)
    n = len(curves)
    for i, (label, (t, y)) in enumerate(curves.items()):
        every = max(len(t) // 8, 1)
        note = f", overlaps {', '.join(hides[label])}" if hides[label] else ""
        ax.plot(t, y, color=palette[label], lw=2, ls=LINE_STYLES[i % len(LINE_STYLES)],
                marker=MARKERS[i % len(MARKERS)], ms=6, markevery=(int(i * every / max(n, 1)), every),
                label=f"{label} ({legend[label]}{note})")


def plot_total_torque(results: Mapping[str, EpisodeResult], path: str) -> str:
    """Fig. 8: accumulated total torque ∫₀ᵗΣ|τᵢ|dt [N·m·s] vs time, every policy on one axis."""
    fig, ax = _single_axis("Accumulated total joint torque")
    curves = {label: (_trace(r).t, _trace(r).torque) for label, r in results.items()}
    legend = {label: f"{_trace(r).torque[-1]:.2f} N·m·s{'' if r.info.get('success') else ', failed'}"
              for label, r in results.items()}
    _plot_curves(ax, curves, legend)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("∫Σ|τᵢ|dt [N·m·s]")
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_dme_deviation(results: Mapping[str, EpisodeResult], path: str) -> str:
    """Fig. 9: angle between the DME major axis and the motion direction [deg] vs time."""
    fig, ax = _single_axis("Deviation of the DME major axis from the direction of hand motion")
    curves = {label: (_trace(r).t, np.degrees(_trace(r).dme_deviation)) for label, r in results.items()}
    legend = {label: f"mean {np.nanmean(dev[1:]):.1f}°" for label, (_, dev) in curves.items()}
    _plot_curves(ax, curves, legend)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("deviation [deg]")
    ax.set_ylim(0.0, 90.0)
    ax.set_yticks(np.arange(0, 91, 15))
    ax.legend(fontsize=8)
    return _save(fig, path)


def ellipse_axes(G: np.ndarray) -> tuple[float, float, float]:
    """(major, minor semi-axis [(m/s²)/(N·m)], major-axis angle α [rad]) of vᵀGv ≤ 1 (eq. 6)."""
    axis = dme.major_axis(G)
    return 1.0 / math.sqrt(max(axis.lam_min, 1e-300)), 1.0 / math.sqrt(max(axis.lam_max, 1e-300)), axis.alpha


def _path_indices(trace: EpisodeTrace, count: int) -> np.ndarray:
    """``count`` sample indices evenly spaced along the hand path's length [m], first and last
    included (evenly in time where the hand does not move)."""
    steps = np.linalg.norm(np.diff(trace.hand, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(np.where(np.isfinite(steps), steps, 0.0))])
    if arc[-1] <= 1e-9:
        return _snapshot_indices(trace, count)
    return np.unique([int(np.argmin(np.abs(arc - s))) for s in np.linspace(0.0, arc[-1], count)])


#: Time colours of the DME ellipses: viridis without its palest yellow (which would vanish at 30 % fill).
ELLIPSE_CMAP = colors.ListedColormap(cm.viridis(np.linspace(0.0, 0.85, 256)), name="viridis_dark")


def plot_dme_ellipses(results: Mapping[str, EpisodeResult], path: str, instants: int = 5,
                      size: float = 0.3) -> str:
    """DME at the hand at ``instants`` points evenly spaced along the hand path (the hand
    slows down near the start and the target, so instants evenly spaced in time would stack
    there), zoomed on the hand path; colour = time [s], with a colour bar.

    One scale for all panels: the largest major semi-axis drawn is ``size`` × the longest
    hand path's extent. The line through each ellipse is its major axis; the colour bar's
    ticks are the instants drawn.
    """
    traces = [_trace(r) for r in results.values()]
    picks = {label: _path_indices(_trace(r), instants) for label, r in results.items()}
    majors = [ellipse_axes(t.G[k])[0] for t, ks in zip(traces, picks.values()) for k in ks
              if np.all(np.isfinite(t.G[k]))]
    hands = np.concatenate([t.hand for t in traces])
    hands = hands[np.all(np.isfinite(hands), axis=1)]
    extent = float(np.max(np.ptp(hands, axis=0))) if len(hands) else 1.0
    scale = size * extent / max(majors) if majors else 1.0
    fig, axes = _map_panels(len(results), *_limits(hands, pad=1.15 * size * extent))
    norm = colors.Normalize(0.0, max(float(t.t[-1]) for t in traces))
    for ax, (label, result) in zip(axes, results.items()):
        trace = _trace(result)
        for k in picks[label]:
            _draw_robot(ax, trace, k, "0.55", alpha=0.5, lw=1.2)
        _draw_task(ax, result)
        ax.plot(trace.hand[:, 0], trace.hand[:, 1], "-", color="crimson", lw=2.4, alpha=0.8, label="hand path",
                zorder=3)
        ax.plot([], [], "-", color="0.55", alpha=0.5, lw=1.2, label="arm (and base) at the DME instants")
        drawn = [k for k in picks[label] if np.all(np.isfinite(trace.G[k]))]
        for n, k in enumerate(drawn):
            color = ELLIPSE_CMAP(norm(trace.t[k]))
            major, minor, alpha = ellipse_axes(trace.G[k])
            centre = trace.hand[k]
            ax.add_patch(Ellipse(centre, 2 * scale * major, 2 * scale * minor, angle=math.degrees(alpha),
                                 facecolor=(*color[:3], 0.25), edgecolor=color, lw=1.5,
                                 label="DME ellipse (colour: t)" if n == 0 else None))
            tip = scale * major * np.array([math.cos(alpha), math.sin(alpha)])
            ax.plot([centre[0] - tip[0], centre[0] + tip[0]], [centre[1] - tip[1], centre[1] + tip[1]], "-",
                    color=color, lw=1.8, label="its major axis" if n == 0 else None)
        ax.set_title(f"{label}: mean deviation {np.degrees(np.nanmean(trace.dme_deviation[1:])):.1f}°")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 4), fontsize=8, frameon=False)
    bar = fig.colorbar(cm.ScalarMappable(norm=norm, cmap=ELLIPSE_CMAP), ax=axes, label="t [s] (DME instants)",
                       shrink=0.8)
    bar.set_ticks(sorted({round(float(_trace(r).t[k]), 1) for label, r in results.items() for k in picks[label]}))
    fig.suptitle(f"DME at the hand at {instants} points evenly spaced along the path: semi-axes 1/√λ of G, "
                 f"drawn at {scale:.3g} m per (m/s²)/(N·m)")
    return _save(fig, path)


def make_figures(results: Mapping[str, EpisodeResult], out_dir: str) -> dict[str, str]:
    """Every figure of :data:`FIGURE_FILES` into ``out_dir``; {key: path}."""
    if not results:
        return {}
    plotters = {"motion": plot_motion, "joint_angles": plot_joint_angles, "joint_torques": plot_joint_torques,
                "total_torque": plot_total_torque, "dme_deviation": plot_dme_deviation,
                "dme_ellipses": plot_dme_ellipses}
    return {key: plotters[key](results, os.path.join(out_dir, name)) for key, name in FIGURE_FILES.items()}
