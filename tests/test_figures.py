"""Figure details a reader relies on: which curves overlap, the torque panels' scales and
clipped spike, the ellipses' time colour bar, the annotated GIF frames."""

from __future__ import annotations

import inspect

import numpy as np
import pytest
from matplotlib.patches import Ellipse

from evaluate import figures
from evaluate.animation import MARKERS, annotate_frames, write_gif
from evaluate.figures import clip_spikes, overlapping
from evaluate.rollout import EpisodeResult, EpisodeTrace


def _result(tau: np.ndarray) -> EpisodeResult:
    """A recorded episode with torques ``tau`` [n×3] [N·m], the hand on a minimum-jerk line of 10 s."""
    n = len(tau)
    t = np.linspace(0.0, 10.0, n)
    s = 10 * (t / 10) ** 3 - 15 * (t / 10) ** 4 + 6 * (t / 10) ** 5  # slow at both ends
    start, target = np.array([8.0, -2.5]), np.array([6.7, -1.8])
    hand = start + s[:, None] * (target - start)
    joints = np.stack([np.zeros((n, 2)), hand / 3, 2 * hand / 3, hand], axis=1)
    base = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]) * 0.5
    G = np.array([[4.0, 1.0], [1.0, 2.0]]) * (1.0 + s)[:, None, None]
    trace = EpisodeTrace(t=t, qpos=np.zeros((n, 6)), tau=tau, torque=np.cumsum(np.abs(tau).sum(axis=1)) * 0.1,
                         dme_deviation=np.full(n, 0.5), hand=hand, joints=joints,
                         base_corners=np.repeat(base[None], n, axis=0), G=G, reference=hand)
    return EpisodeResult(info={"success": True, "episode_torque": float(trace.torque[-1])}, steps=n - 1, seed=None,
                         task="reference", q0=np.zeros(3), start=start, target=target, clipped_actions=0,
                         trace=trace)


@pytest.fixture
def drawn(monkeypatch):
    """{path: Figure} of what the plotters save (nothing is written)."""
    saved = {}
    monkeypatch.setattr(figures, "_save", lambda fig, path: saved.setdefault(path, fig) and path)
    return saved


def _torques(n: int = 101, spike: float | None = None) -> np.ndarray:
    t = np.linspace(0.0, 10.0, n)
    tau = np.stack([20 * np.sin(t / 3), 5 * np.sin(t), -3 * np.sin(t / 2)], axis=1)
    if spike is not None:
        tau[1] = [0.9 * spike, spike, -0.2 * spike]  # the optimum's first step: every joint at once
    return tau


def test_clip_spikes_keeps_smooth_data_whole_and_clips_a_one_sample_spike():
    smooth = _torques()
    (lo, hi), peaks = clip_spikes(smooth)
    assert peaks == [] and lo <= smooth.min() and hi >= smooth.max()
    spiky = _torques(spike=200.0) * 0.25  # the rest within ±5 N·m; 45 and 50 N·m spikes, −10 N·m not one
    (lo, hi), peaks = clip_spikes(spiky)
    rest = np.delete(spiky, 1, axis=0)
    assert lo <= min(rest.min(), -10.0) and hi >= rest.max() and hi < 45.0
    assert [(i, k) for i, k, _ in peaks] == [(0, 1), (1, 1)]
    assert [v for _, _, v in peaks] == pytest.approx([45.0, 50.0])
    assert clip_spikes(np.zeros((5, 3))) == ((-1.0, 1.0), [])


def test_torque_panels_have_their_own_scale_an_annotated_clip_and_one_legend_for_all(drawn):
    results = {"smooth": _result(_torques()), "spiky": _result(_torques(spike=195.0))}
    fig = drawn[figures.plot_joint_torques(results, "fig4.png")]
    smooth, spiky = fig.axes
    assert smooth.get_ylim() != spiky.get_ylim()
    lo, hi = smooth.get_ylim()
    assert lo <= _torques().min() and hi >= _torques().max() and not smooth.texts
    lo, hi = spiky.get_ylim()
    assert hi < 175.5 and lo <= -39.0  # τ1, τ2 clipped; τ3's −39 N·m is within 4× the rest, so shown
    note = " ".join(text.get_text() for text in spiky.texts)
    assert "clipped" in note and "t = 0.1 s: τ1 175.5, τ2 195.0 N·m" in note and "39.0" not in note
    assert all(ax.get_legend() is None for ax in fig.axes)
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["τ1", "τ2", "τ3"]


def test_dme_ellipses_are_spread_along_the_path_and_coloured_by_time_with_a_colour_bar(drawn):
    fig = drawn[figures.plot_dme_ellipses({"a": _result(_torques()), "b": _result(_torques())}, "dme.png",
                                          instants=5)]
    panel, bar = fig.axes[0], fig.axes[-1]
    assert "t [s]" in bar.get_ylabel()
    ellipses = [p for p in panel.patches if isinstance(p, Ellipse)]
    assert len(ellipses) == 5 and len({p.get_edgecolor() for p in ellipses}) == 5
    centres = np.array([p.center for p in ellipses])
    gaps = np.linalg.norm(np.diff(centres, axis=0), axis=1)
    assert gaps.max() < 1.2 * gaps.min()  # evenly spaced in time, the end gaps would be ~5× shorter
    ticks = bar.get_yticks()
    assert ticks[0] == 0.0 and ticks[-1] == 10.0 and len(ticks) == 5


def test_overlapping_names_the_curves_hidden_under_a_later_one():
    t = np.linspace(0.0, 10.0, 101)
    curves = {"pinv": (t, 18.0 * t), "dme": (t, 18.0 * t + 0.5), "rns": (t, 12.0 * t),
              "short": (t[:50], 18.0 * t[:50])}  # another time grid: not compared
    hides = overlapping(curves)  # range 180: 0.5 is within 1 %, the 60 gap of rns is not
    assert hides == {"pinv": [], "dme": ["pinv"], "rns": [], "short": []}
    assert overlapping(curves, tolerance=1e-4)["dme"] == []
    nan = np.full_like(t, np.nan)
    assert overlapping({"a": (t, nan), "b": (t, nan)}) == {"a": [], "b": []}


def test_gif_frames_keep_their_size_and_carry_title_and_legend():
    raw = np.full((480, 480, 3), 90, dtype=np.uint8)
    frames = annotate_frames([raw, raw], [0.0, 0.2], "dme")
    assert frames.shape == (2, 480, 480, 3) and frames.dtype == np.uint8
    top, bottom_left = frames[0, :40, 150:330], frames[0, -120:, :200]
    assert np.any(top != 90) and np.any(bottom_left != 90)  # the title bar and the legend
    assert not np.array_equal(frames[0][:40], frames[1][:40])  # the time in the title changes
    assert np.array_equal(frames[0, 200:280, 350:], raw[200:280, 350:])  # the scene itself is untouched
    assert {name for name, _, _ in MARKERS} >= {"target", "reference point p_ref(t)"}


def test_episode_gif_is_at_least_480_px_by_default():
    assert inspect.signature(write_gif).parameters["size"].default >= 480
