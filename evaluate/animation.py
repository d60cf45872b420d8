"""An animated GIF of one episode from the env's own ``rgb_array`` rendering (top camera)."""

from __future__ import annotations

import os
from typing import Any

import imageio.v3 as iio
import numpy as np

from evaluate.rollout import EpisodeResult, make_env, run_episode
from policies import Policy


def write_gif(policy: Policy, path: str, task: str = "reference", seed: int | None = None, size: int = 240,
              every: int = 2, **env_kwargs: Any) -> EpisodeResult:
    """Run one episode, render every ``every``-th agent step at ``size``×``size`` px, save a looping GIF.

    The GIF plays in real time (frame duration = ``every`` × agent step). Returns the
    episode's result (its trace holds the frames [H, W, 3] uint8).
    """
    env = make_env(task, render_mode="rgb_array", width=size, height=size, **env_kwargs)
    try:
        result = run_episode(policy, env, seed=seed, record=True, render_every=every)
        frame_ms = 1000.0 * every * env.unwrapped.agent_dt
    finally:
        env.close()  # free the GL context now, not at interpreter shutdown
    frames = np.stack(result.trace.frames)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    iio.imwrite(path, frames, extension=".gif", duration=frame_ms, loop=0)
    return result
