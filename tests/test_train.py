"""The training CLI: a tiny run, resume, wrappers, bad flags and bad model paths."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

from policies import DEFAULT_MODEL_DIR, ModelLoadError, PseudoInverse, make_policy
from policies.base import rollout
from train.__main__ import main as train_main
from train.wrappers import NullSpeedActionWrapper, RelativeTorqueReward, ResidualActionWrapper

TINY = ["--timesteps", "512", "--n-envs", "1", "--eval-freq", "256", "--save-freq", "256", "--no-progress-bar",
        "-v", "0", "--hyperparams", "n_steps:128", "batch_size:64", "n_epochs:2",
        "--env-kwargs", "duration:2.0"]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("logs")
    assert train_main([*TINY, "-f", str(folder), "--name", "tiny"]) == 0
    return os.path.join(folder, "ppo", "tiny")


def test_tiny_run_writes_a_loadable_model(tiny_run):
    for name in ("model.zip", "vecnormalize.pkl", "policy.json", "config.yml", "command.txt", "metadata.json",
                 "best/model.zip", "best/vecnormalize.pkl"):
        assert os.path.isfile(os.path.join(tiny_run, name)), name
    meta = json.load(open(os.path.join(tiny_run, "metadata.json")))
    assert meta["num_timesteps"] >= 512 and meta["package_version"]
    assert any(f.endswith("_steps.zip") for f in os.listdir(os.path.join(tiny_run, "checkpoints")))
    from evaluate.rollout import run_episode

    env = gym.make("SpaceManipulator-v0", duration=2.0)
    result = run_episode(make_policy(f"ppo:{tiny_run}"), env)
    assert np.isfinite(result.info["episode_torque"])


def test_resume_continues_timesteps_and_normalization(tiny_run, tmp_path):
    import pickle

    before = pickle.load(open(os.path.join(tiny_run, "vecnormalize.pkl"), "rb"))
    assert train_main([*TINY, "-f", str(tmp_path), "--name", "resumed", "--resume", tiny_run]) == 0
    folder = tmp_path / "ppo" / "resumed"
    meta = json.load(open(folder / "metadata.json"))
    assert meta["resumed_at_timesteps"] >= 512
    assert meta["num_timesteps"] >= meta["resumed_at_timesteps"] + 512
    after = pickle.load(open(folder / "vecnormalize.pkl", "rb"))
    assert after.obs_rms.count > before.obs_rms.count  # statistics carried on, not restarted


def test_bad_flags_exit_2_with_usage(capsys):
    for argv in (["--algo", "sac"], ["--timesteps", "many"], ["--task", "orbit"], ["--env-kwargs", "novalue"],
                 ["--seed", "1005"]):
        with pytest.raises(SystemExit) as exc:
            train_main(argv)
        assert exc.value.code == 2
        assert "usage:" in capsys.readouterr().err


def test_missing_or_corrupt_model_paths_give_clear_errors(tmp_path, capsys):
    with pytest.raises(FileNotFoundError, match="model path not found"):
        make_policy(f"ppo:{tmp_path / 'nothing'}")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "model.zip").write_bytes(b"not a zip file")
    with pytest.raises(ModelLoadError, match="not a valid SB3 model"):
        make_policy(f"ppo:{bad}")
    assert train_main([*TINY, "-f", str(tmp_path), "--resume", str(tmp_path / "nothing")]) == 2
    assert "--resume path not found" in capsys.readouterr().err


def test_residual_wrapper_with_zero_residual_is_the_expert():
    base = gym.make("SpaceManipulator-v0")
    base.reset()
    expert_info = rollout(base, make_policy("dme-gradient", gain=0.2), {})
    env = ResidualActionWrapper(gym.make("SpaceManipulator-v0"), expert="dme-gradient",
                                expert_kwargs={"gain": 0.2})
    env.reset()
    while True:
        _, _, terminated, truncated, info = env.step(np.zeros(3))
        if terminated or truncated:
            break
    assert info["episode_torque"] == pytest.approx(expert_info["episode_torque"], rel=1e-12)


def test_null_speed_and_relative_reward_wrappers():
    env = RelativeTorqueReward(gym.make("SpaceManipulator-v0"))
    _, info = env.reset()
    plain = gym.make("SpaceManipulator-v0")
    plain.reset()
    assert info["pinv_torque"] == pytest.approx(rollout(plain, PseudoInverse(), {})["episode_torque"])
    total = 0.0
    while True:
        _, reward, terminated, truncated, step_info = env.step(np.zeros(3))
        total += step_info["reward_torque"]
        assert reward == pytest.approx(step_info["reward_torque"] + step_info["reward_tracking"] + step_info["reward_failure"])
        if terminated or truncated:
            break
    assert total == pytest.approx(-100.0)  # pinv's own torque ratio is 1
    wrapped = NullSpeedActionWrapper(gym.make("SpaceManipulator-v0"))
    wrapped.reset()
    assert wrapped.action_space.shape == (1,)
    n = wrapped.unwrapped.null_vector()
    np.testing.assert_allclose(wrapped.action(np.array([0.5])), 0.5 * n, rtol=1e-6)


def test_shipped_checkpoint_succeeds_on_reference_task():
    from evaluate.rollout import run_episode

    assert os.path.isfile(os.path.join(DEFAULT_MODEL_DIR, "model.zip")), "ship policies/pretrained/ppo"
    result = run_episode(make_policy("ppo"), gym.make("SpaceManipulator-v0"))
    assert result.info["success"]


def test_console_help_runs():
    out = subprocess.run([sys.executable, "-m", "train", "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "--residual" in out.stdout and "--bc-warmstart" in out.stdout


def test_bc_warmstart_imitates_the_expert(tmp_path):
    config = tmp_path / "bc.yml"
    config.write_text(
        "SpaceManipulator-v0:\n"
        "  residual: false\n  action_mode: null_speed\n  bc_expert: rns\n"
        "  normalize: {norm_obs: true, norm_reward: true}\n"
        "  n_steps: 128\n  batch_size: 64\n  n_epochs: 1\n"
        "  policy_kwargs: {log_std_init: -2.0}\n")
    argv = ["--config", str(config), "--timesteps", "128", "--eval-freq", "0", "--save-freq", "0",
            "--no-progress-bar", "-v", "0", "--env-kwargs", "duration:2.0", "-f", str(tmp_path), "--name", "bc",
            "--bc-warmstart", "400"]
    assert train_main(argv) == 0
    meta = json.load(open(tmp_path / "ppo" / "bc" / "metadata.json"))
    assert meta["bc_samples"] == 400
    # a zero-mean actor would score the targets' mean square; imitation must do far better
    assert meta["bc_final_loss"] < 0.2 * meta["bc_target_mean_square"]


def test_noise_cost_report(capsys):
    from train.noise_cost import main as noise_main

    assert noise_main(["--sigmas", "0.03", "--seeds", "1"]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    speed = float(line.split("speed: ×")[1].split()[0])
    rate = float(line.split("): ×")[1])
    assert speed > 1.5 and rate < 1.05  # white speed noise is costly, rate noise is not
