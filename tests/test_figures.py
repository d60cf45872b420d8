"""Figure details a reader relies on: which curves overlap, the annotated GIF frames."""

from __future__ import annotations

import inspect

import numpy as np

from evaluate.animation import MARKERS, annotate_frames, write_gif
from evaluate.figures import overlapping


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
