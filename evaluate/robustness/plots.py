"""The robustness board's figures: ``robustness.png`` and ``estimator.png``."""

from __future__ import annotations

from typing import Any, Sequence

from evaluate.robustness.settings import ESTIMATE_TIMES


#: The panels' order and titles: what the computed-torque controller's model knows.
MODEL_TITLES = {"exact": "exact model (payload known)", "nominal": "nominal model (payload unknown)",
                "estimated": "estimated model (payload estimated on-line)"}


def draw_board(table: list[dict[str, Any]], models: Sequence[str], path: str) -> None:
    """Median torque (top row) and success (bottom row) against payload: a column per controller model,
    a colour per policy, the y axes shared along each row, one legend."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    models = [m for m in MODEL_TITLES if m in models] + [m for m in models if m not in MODEL_TITLES]
    labels = list(dict.fromkeys(r["policy"] for r in table))
    colours = {label: f"C{i}" for i, label in enumerate(labels)}
    fig = Figure(figsize=(4.2 * len(models) + 1.8, 7.2), dpi=120, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, len(models), sharex=True, sharey="row", squeeze=False)
    for column, model in enumerate(models):
        ax_t, ax_s = axes[0, column], axes[1, column]
        for label in labels:
            rows = sorted((r for r in table if r["policy"] == label and r["controller_model"] == model),
                          key=lambda r: r["payload_mass"])
            if not rows:
                continue
            x = [r["payload_mass"] for r in rows]
            torque = [float("nan") if r["torque_median"] is None else r["torque_median"] for r in rows]
            ax_t.plot(x, torque, "-", marker="o", ms=3.5, lw=1.6, color=colours[label], label=label)
            ax_s.plot(x, [100.0 * r["successes"] / r["episodes"] for r in rows], "-", marker="o", ms=3.5, lw=1.6,
                      color=colours[label])
        ax_t.set_title(MODEL_TITLES.get(model, model), fontsize=10)
        ax_s.set_xlabel("payload at the hand [kg]")
        for ax in (ax_t, ax_s):
            ax.grid(True, alpha=0.3)
    axes[0, 0].set_ylabel("median torque ∫Σ|τ|dt [N·m·s]\n(successful tasks, MuJoCo)")
    axes[1, 0].set_ylabel("successful tasks [%]\n(final error < 1 cm, tracking < 5 cm)")
    axes[1, 0].set_ylim(min([95.0] + [100.0 * r["successes"] / r["episodes"] - 5.0 for r in table]), 101.0)
    handles, names = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, names, loc="outside right center", title="policy", fontsize=9)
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
