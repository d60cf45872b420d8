"""The training command line's edges: refusals before torch loads, the env's unknown settings, every
shipped config loading, and the smoke run of the whole pipeline."""

from __future__ import annotations

import glob
import json
import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

from train.config import RunConfig

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HEAVY = ("torch", "stable_baselines3", "mujoco", "numba")

#: Runs ``train.__main__.main`` on argv (sys.argv[1:]) after ``SETUP``, then prints which heavy modules loaded.
PROBE = """
import json, sys
{setup}
from train.__main__ import main
status = main(sys.argv[1:])
print(json.dumps([name for name in {heavy!r} if name in sys.modules]))
sys.exit(status)
"""


def _refusal(argv: list[str], setup: str = "") -> tuple[str, list[str]]:
    """(stderr, heavy modules loaded) of a ``python -m train`` that must refuse ``argv`` with exit status 2."""
    code = PROBE.format(setup=setup, heavy=HEAVY)
    done = subprocess.run([sys.executable, "-c", code, *argv], cwd=ROOT, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": ROOT}, timeout=120)
    assert done.returncode == 2, (done.stdout, done.stderr)
    return done.stderr, json.loads(done.stdout.strip().splitlines()[-1])


def test_optimize_without_optuna_names_the_extra_before_torch_loads():
    err, loaded = _refusal(["--optimize"], setup="sys.modules['optuna'] = None  # as if it were not installed")
    assert err.count("\n") == 1 and 'pip install -e ".[optimize]"' in err and "optuna" in err, err
    assert loaded == [], loaded


@pytest.mark.parametrize("pair, words", [
    ("payload_mass:-5", ["payload_mass must be a non-negative finite number, got -5"]),
    ("durration:2", ["SpaceManipulator-v0 has no setting 'durration'", "did you mean 'duration'"]),
    ("control_dt:0", ["control_dt must be a positive finite number"]),
])
def test_a_bad_env_setting_is_refused_in_one_line_before_torch_loads(pair, words):
    err, loaded = _refusal(["--env-kwargs", pair])
    assert err.count("\n") == 1 and err.startswith("python -m train: error: env.kwargs:"), err
    assert all(word in err for word in words), err
    assert loaded == [], loaded  # neither torch, SB3, MuJoCo nor numba


def test_an_unknown_env_kwarg_names_the_env_and_the_closest_setting():
    with pytest.raises(ValueError, match="SpaceManipulator-v0 has no setting 'durration' \\(did you mean "
                                         "'duration'\\?\\); its settings are task, duration"):
        gym.make("SpaceManipulator-v0", durration=2.0)
    with pytest.raises(ValueError, match="no setting 'colour'; .*keyword arguments camera_id"):
        gym.make("SpaceManipulator-v0", colour="red")
    env = gym.make("SpaceManipulator-v0", max_geom=500, duration=2.0)  # MujocoEnv's own arguments pass through
    assert env.unwrapped.settings.duration == 2.0
    env.close()


SHIPPED = sorted(glob.glob(os.path.join(ROOT, "train", "configs", "*.yml"))
                 + glob.glob(os.path.join(ROOT, "results", "optuna", "*", "best.yml")))
RUN_FOLDERS = sorted(os.path.dirname(p) for p in glob.glob(os.path.join(ROOT, "policies", "pretrained", "*",
                                                                        "config.yml")))


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: os.path.relpath(p, ROOT))
def test_every_shipped_config_file_loads(path):
    cfg = RunConfig.from_file(path)
    assert cfg.action_spec().action_mode == cfg.action.mode
    assert RunConfig.from_block(cfg.to_block(), cfg.env.id) == cfg  # config.yml round trip


@pytest.mark.parametrize("folder", RUN_FOLDERS, ids=os.path.basename)
def test_every_shipped_run_folder_loads_as_trained(folder):
    cfg = RunConfig.from_run_folder(folder)
    with open(os.path.join(folder, "policy.json")) as f:
        policy = json.load(f)
    assert cfg.action.mode == policy["action_mode"] and cfg.env.kwargs == policy["env_kwargs"]
    assert len(RUN_FOLDERS) >= 2  # ppo and ppo-scratch


def test_dotted_names_are_the_only_spelling_of_a_setting():
    assert RunConfig.from_block({"dagger.rounds": 1}).dagger.rounds == 1
    with pytest.raises(ValueError, match="unknown key\\(s\\) 'dagger_rounds'"):
        RunConfig.from_block({"dagger_rounds": 1})
    with pytest.raises(ValueError, match="unknown setting 'dagger_rounds'"):
        RunConfig().replace(dagger_rounds=1)


def test_the_smoke_config_runs_the_whole_pipeline_into_a_run_folder(tmp_path):
    """``python -m train --config train/configs/smoke.yml``: clone, DAgger, PPO and MuJoCo evaluations on tiny
    budgets, with the two returns of the log labelled."""
    done = subprocess.run([sys.executable, "-m", "train", "--config", "train/configs/smoke.yml", "-f", str(tmp_path),
                           "--name", "smoke", "--no-progress-bar"], cwd=ROOT, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": ROOT}, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    run = tmp_path / "ppo" / "smoke"
    for name in ("model.zip", "vecnormalize.pkl", "policy.json", "config.yml", "metadata.json", "evaluations.npz",
                 "best/model.zip", "stages/clone/model.zip", "stages/dagger/model.zip"):
        assert (run / name).is_file(), name
    meta = json.loads((run / "metadata.json").read_text())
    assert meta["dataset_tasks"] == 16 and meta["num_timesteps"] == 1600
    with np.load(run / "evaluations.npz") as log:
        assert log["timesteps"].tolist() == [0, 800, 1600] and np.isfinite(log["median_ratio"]).all()
    out = done.stdout
    assert "rollout/ep_rew_mean = training episodes (the twin vector env ×8" in out
    assert "eval/mean_reward = MuJoCo episodes on validation tasks 900–901" in out
    assert out.count("(MuJoCo, 2 validation tasks, deterministic): return ") == 3
    assert "episode_reward=" not in out  # EvalCallback's own, unlabelled line
