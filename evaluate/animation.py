"""An animated GIF of one episode from the env's own ``rgb_array`` rendering (top camera).

Each frame is the env's image with the policy and the time as its title and a legend of
the markers drawn over it (matplotlib, Agg canvas), at the rendered size.
"""

from __future__ import annotations

import os
from typing import Any, Sequence

import imageio.v3 as iio
import numpy as np

from evaluate.rollout import EpisodeResult, make_env, run_episode
from policies import Policy

#: The markers of ``SpaceManipulatorEnv.render`` and the MJCF's sites: (label, RGB, relative size).
MARKERS = (
    ("target", (0.1, 1.0, 0.2), 1.0),
    ("reference point p_ref(t)", (1.0, 1.0, 1.0), 0.6),
    ("straight line to the target", (0.1, 1.0, 0.2), 0.3),
    ("hand (site)", (1.0, 0.2, 0.2), 0.6),
    ("base centre (site)", (1.0, 1.0, 0.0), 0.6),
)


def annotate_frames(frames: Sequence[np.ndarray], times: Sequence[float], label: str) -> np.ndarray:
    """Frames [n, H, W, 3] uint8 with "``label``, t = … s" on top and the marker legend.

    The output has the input's size; text scales with it.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    height, width = frames[0].shape[:2]
    dpi = 100
    fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.set_axis_off()
    image = ax.imshow(frames[0], interpolation="nearest")
    font = max(height / 40.0, 4.0)
    title = ax.text(0.5, 0.985, "", transform=ax.transAxes, ha="center", va="top", color="w", fontsize=1.3 * font,
                    bbox=dict(facecolor="k", alpha=0.55, edgecolor="none", pad=2))
    handles = [Line2D([], [], ls="none", marker="o", ms=font * (0.5 + size), color=rgb, mec="k", mew=0.4, label=name)
               for name, rgb, size in MARKERS]
    ax.legend(handles=handles, loc="lower left", fontsize=font, framealpha=0.6, facecolor="k", labelcolor="w",
              edgecolor="none", borderpad=0.4, handletextpad=0.3, labelspacing=0.25)
    out = []
    for frame, t in zip(frames, times):
        image.set_data(frame)
        title.set_text(f"{label}, t = {t:4.1f} s")
        canvas.draw()
        out.append(np.asarray(canvas.buffer_rgba())[:height, :width, :3].copy())
    return np.stack(out)


def write_gif(policy: Policy, path: str, task: str = "reference", seed: int | None = None, size: int = 480,
              every: int = 2, label: str | None = None, **env_kwargs: Any) -> EpisodeResult:
    """Run one episode, render every ``every``-th agent step at ``size``×``size`` px, save a looping GIF.

    The GIF plays in real time (frame duration = ``every`` × agent step) and is titled with
    ``label`` (default ``policy.name``) and the time. Returns the episode's result (its
    trace holds the raw frames [H, W, 3] uint8).
    """
    env = make_env(task, policy, render_mode="rgb_array", width=size, height=size, **env_kwargs)
    try:
        result = run_episode(policy, env, seed=seed, record=True, render_every=every)
        frame_ms = 1000.0 * every * env.unwrapped.settings.agent_dt
    finally:
        env.close()  # free the GL context now, not at interpreter shutdown
    n = len(result.trace.t)
    times = [result.trace.t[k] for k in range(n) if k % every == 0 or k == n - 1]  # the recorder's frame steps
    frames = annotate_frames(result.trace.frames, times, label or policy.name)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    iio.imwrite(path, frames, extension=".gif", duration=frame_ms, loop=0)
    return result
