"""The training stages end to end on a few solved tasks: clone → DAgger → twin gradients → PPO.

The shipped config runs the same stages on 5,120 tasks (about half an hour); here they run on
3 training and 2 validation tasks with the eager twin, a DAgger re-plan at one checkpoint and
a tiny solver, so that every stage, snapshot and metric is exercised in about a minute.
"""

from __future__ import annotations

import json
import os

import gymnasium as gym
import numpy as np
import pytest

from policies import make_policy, profile_set
from train.__main__ import main as train_main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _subset(source: str, count: int, folder) -> str:
    """The first ``count`` tasks of a shipped profile set, as a set of its own in ``folder``."""
    part = profile_set.load(os.path.join(ROOT, source)).select(slice(0, count))
    profile_set.write_part(str(folder), part)
    return str(folder)


def test_a_tiny_staged_run_writes_each_stage_and_its_scores(tmp_path):

    train_set = _subset("train/data/optimal_profiles", 3, tmp_path / "train")
    validation_set = _subset("train/data/validation_profiles", 2, tmp_path / "validation")
    argv = ["--timesteps", "32", "--n-envs", "2", "--eval-freq", "0", "--save-freq", "0", "--no-progress-bar",
            "-v", "0", "--seed", "3", "-f", str(tmp_path / "logs"), "--name", "staged",
            "--hyperparams", f"dataset:{train_set}", f"validation_dataset:{validation_set}", "clone_epochs:2",
            "clone_batch:64", "dagger_rounds:1", "dagger_tasks:2", "dagger_epochs:1", "dagger.checkpoints:[50]",
            "dagger.span:5", "dagger.solver:{'restarts': 2, 'coarse_evals': 2, 'keep': 1, 'fine_evals': 1}",
            "critic_warmup:1", "n_steps:16", "batch_size:32",
            "n_epochs:1", "eval_seeds:900-901"]
    assert train_main(argv) == 0
    run = tmp_path / "logs" / "ppo" / "staged"
    meta = json.load(open(run / "metadata.json"))
    assert meta["dataset_tasks"] == 3 and meta["num_timesteps"] >= 32
    for stage in ("clone", "dagger"):
        assert (run / "stages" / stage / "model.zip").is_file(), stage
        scores = [meta[f"{stage}_validation_{k}"] for k in ("to_optimum", "to_pinv", "success")]
        assert all(np.isfinite(scores)) and scores[0] > 0.5 and 0.0 <= scores[2] <= 1.0, (stage, scores)
    assert meta["dagger1_seconds"] > 0 and np.isfinite(meta["clone_loss"])
    # each snapshot is an SB3 model the loader replays in MuJoCo
    env = gym.make("SpaceManipulator-v0", task="random")
    from evaluate.rollout import run_episode

    info = run_episode(make_policy(f"ppo:{run / 'stages' / 'clone'}"), env, seed=900).info
    assert np.isfinite(info["episode_torque"])


def test_stages_refuse_sets_from_the_wrong_seed_range(tmp_path):
    validation_set = _subset("train/data/validation_profiles", 2, tmp_path / "validation")
    argv = ["--timesteps", "32", "--n-envs", "2", "--eval-freq", "0", "--no-progress-bar", "-v", "0",
            "-f", str(tmp_path / "logs"), "--name", "wrong", "--hyperparams", f"dataset:{validation_set}",
            f"validation_dataset:{validation_set}"]
    assert train_main(argv) == 2
    assert not (tmp_path / "logs" / "ppo" / "wrong").exists()  # no stub run folder


@pytest.mark.parametrize("key", ["dagger.rounds", "clone.epochs", "clone.tasks"])
def test_negative_stage_sizes_are_refused(key):
    from train.config import RunConfig

    with pytest.raises(ValueError, match=f"{key} must be non-negative"):
        RunConfig.from_block({key: -1})
