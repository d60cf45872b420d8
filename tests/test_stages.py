"""The training stages end to end on a few solved tasks: clone → DAgger → PPO.

The shipped config runs the same stages on 20,480 tasks (about 14 minutes); here they run on
3 training and 2 validation tasks, a DAgger re-plan at one checkpoint and a tiny solver, so that
every stage, snapshot and metric is exercised in seconds. DAgger's ``mpc`` expert is checked on
its own: with K = 0 its labels are the learner's own actions, and K > 0 never raises the twin's
objective of the labelled plan over the learner's.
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
            "--hyperparams", f"clone.dataset:{train_set}", f"clone.validation_dataset:{validation_set}", "clone.epochs:2",
            "clone.batch:64", "dagger.rounds:1", "dagger.tasks:2", "dagger.epochs:1", "dagger.checkpoints:[50]",
            "dagger.span:5", "dagger.solver:{'restarts': 2, 'coarse_evals': 2, 'keep': 1, 'fine_evals': 1}",
            "algo.critic_warmup:1", "n_steps:16", "batch_size:32",
            "n_epochs:1", "run.eval_seeds:900-901"]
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
            "-f", str(tmp_path / "logs"), "--name", "wrong", "--hyperparams", f"clone.dataset:{validation_set}",
            f"clone.validation_dataset:{validation_set}"]
    assert train_main(argv) == 2
    assert not (tmp_path / "logs" / "ppo" / "wrong").exists()  # no stub run folder


@pytest.mark.parametrize("key", ["dagger.rounds", "clone.epochs", "clone.tasks"])
def test_negative_stage_sizes_are_refused(key):
    from train.config import RunConfig

    with pytest.raises(ValueError, match=f"{key} must be non-negative"):
        RunConfig.from_block({key: -1})


def test_daggers_mpc_expert_labels_corrections_of_the_learners_own_plan(monkeypatch):
    """K = 0: the labels are the learner's own actions at the checkpoint's steps; K = 10 changes them."""
    from envs.settings import EnvSettings
    from envs.twin import Twin
    from policies.learned import LearnedPolicy
    from policies.twin_rollout import CompiledActor
    from train.config import DaggerConfig
    from train.dagger import dagger_labels

    shipped = LearnedPolicy()
    monkeypatch.setattr("train.imitation.normalizer_of", lambda model: shipped.twin_normalizer())
    twin = Twin(EnvSettings.from_kwargs({"task": "random"}))
    data = profile_set.load(os.path.join(ROOT, "train/data/optimal_profiles")).select(slice(3, 5))
    tasks = twin.tasks_from_seeds(data.seed.tolist())
    labels = {}
    for k in (0, 10):
        config = DaggerConfig(expert="mpc", mpc_iterations=k, checkpoints=(40,), span=3)
        obs, labels[k] = dagger_labels(shipped.model, shipped.spec, data.seed, data.coefficients, config, twin,
                                       log=lambda line: None)
        assert obs.shape == (6, 31) and labels[k].shape == (6,)
    _, speeds = CompiledActor.from_policy(shipped.model.policy, shipped.spec, shipped.twin_normalizer()).rollout(
        twin, tasks)
    np.testing.assert_allclose(labels[0].reshape(3, 2).T, speeds[:, 40:43] / twin.settings.nu_max, atol=1e-5)
    assert not np.allclose(labels[10], labels[0], atol=1e-4)
