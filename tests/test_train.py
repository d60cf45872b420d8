"""The training CLI: a tiny run, resume, wrappers, bad flags and bad model paths."""

from __future__ import annotations

import glob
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
                 ["--seed", "1005"], ["--timesteps", "0"]):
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


def test_per_step_baseline_reward_is_zero_for_the_baseline_and_keeps_the_episode_ratio():
    def torque_return(policy_action, per_step: bool, residual: bool) -> tuple[float, list[float], float]:
        env = RelativeTorqueReward(gym.make("SpaceManipulator-v0", task="random"), baseline="rns", per_step=per_step)
        if residual:
            env = ResidualActionWrapper(env, expert="rns")
        _, info = env.reset(seed=3)
        terms = []
        while True:
            _, _, terminated, truncated, step_info = env.step(policy_action(env))
            terms.append(step_info["reward_torque"])
            if terminated or truncated:
                break
        return sum(terms), terms, step_info["episode_torque"] / info["baseline_torque"]

    # The baseline itself (a zero residual on rns) earns exactly zero at every step.
    _, terms, ratio = torque_return(lambda env: np.zeros(3), per_step=True, residual=True)
    assert ratio == pytest.approx(1.0, rel=1e-12) and max(abs(t) for t in terms) < 1e-9
    # Another policy (pinv): the per-step return is −100·(ratio − 1), the plain one −100·ratio.
    per_step_total, terms, ratio = torque_return(lambda env: np.zeros(3), per_step=True, residual=False)
    plain_total, _, plain_ratio = torque_return(lambda env: np.zeros(3), per_step=False, residual=False)
    assert ratio == pytest.approx(plain_ratio) and abs(ratio - 1.0) > 0.01
    assert per_step_total == pytest.approx(-100.0 * (ratio - 1.0))
    assert plain_total == pytest.approx(-100.0 * ratio)
    assert any(t > 0 for t in terms) or any(t < 0 for t in terms)
    with pytest.raises(AttributeError, match="baseline is not pinv"):
        RelativeTorqueReward(gym.make("SpaceManipulator-v0"), baseline="rns").pinv_torque
    with pytest.raises(ValueError, match="scale must be positive"):
        RelativeTorqueReward(gym.make("SpaceManipulator-v0"), scale=0.0)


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


@pytest.mark.parametrize("residual, expert_spec", [(False, "rns"), (True, "pinv")])
def test_imitation_labels_reproduce_the_expert(residual, expert_spec):
    from train.trainer import imitation_label
    from train.wrappers import NullAccelerationActionWrapper

    def expert_torque() -> float:
        plain = gym.make("SpaceManipulator-v0", task="random")
        plain.reset(seed=11)
        task = plain.unwrapped.task
        return rollout(plain, make_policy(expert_spec), {"q0": task.q0, "target": task.target})["episode_torque"]

    env = gym.make("SpaceManipulator-v0", task="random")
    if residual:
        env = ResidualActionWrapper(env, expert="rns", scale=1.0)
    env = NullAccelerationActionWrapper(env, step=0.5)  # a step large enough that no label clips
    expert = make_policy(expert_spec)
    env.reset(seed=11)
    expert.reset(env)
    while True:
        _, _, terminated, truncated, info = env.step(imitation_label(env, expert, "null_accel").astype(np.float32))
        if terminated or truncated:
            break
    assert info["episode_torque"] == pytest.approx(expert_torque(), rel=1e-4)


def test_bc_seeds_refuse_evaluation_seeds():
    from train.trainer import parse_seed_list

    assert parse_seed_list("100-102,7") == [100, 101, 102, 7]
    assert parse_seed_list([3, 4]) == [3, 4] and parse_seed_list(5) == [5] and parse_seed_list("") == []
    with pytest.raises(ValueError, match="below 1000"):
        from train.trainer import behaviour_cloning

        behaviour_cloning(None, "SpaceManipulator-v0", {"bc_seeds": "998-1001"}, 10, 0)


def test_knot_wrapper_ramps_the_null_speed_and_sums_the_rewards():
    from train.wrappers import NullSpeedKnotWrapper

    env = NullSpeedKnotWrapper(gym.make("SpaceManipulator-v0", duration=2.0), hold=5)
    obs, _ = env.reset()
    assert obs.shape == (32,) and obs[-1] == 0.0
    _, reward, _, _, info = env.step(np.array([0.5]))
    assert env.speed == pytest.approx(0.5) and env.unwrapped.step_count == 5
    assert reward == pytest.approx(info["reward_torque"] + info["reward_tracking"] + info["reward_failure"])
    assert info["reward_torque"] == pytest.approx(-info["torque_integral"])  # weight 1 per N·m·s, summed over 5 steps
    steps = 1
    while True:
        _, _, terminated, truncated, info = env.step(np.array([0.0]))
        steps += 1
        if terminated or truncated:
            break
    assert steps == 4 and info["success"]  # 20 env steps in knots of 5
    with pytest.raises(ValueError, match="positive integer"):
        NullSpeedKnotWrapper(gym.make("SpaceManipulator-v0"), hold=0)


def test_knot_mode_model_replays_identically_through_the_loader(tmp_path):
    from stable_baselines3 import PPO

    from evaluate.rollout import run_episode
    from train.trainer import env_wrapper

    config = tmp_path / "knots.yml"
    config.write_text(
        "SpaceManipulator-v0:\n"
        "  residual: true\n  residual_expert: rns\n  residual_scale: 1.0\n  action_mode: null_knots\n  knot_hold: 5\n"
        "  relative_reward: 100.0\n  relative_per_step: true\n  relative_normalizer: 150.0\n"
        "  normalize: {norm_obs: true, norm_reward: true}\n"
        "  n_steps: 32\n  batch_size: 16\n  n_epochs: 2\n  policy_kwargs: {log_std_init: -1.0}\n")
    argv = ["--config", str(config), "--timesteps", "64", "--n-envs", "1", "--eval-freq", "0", "--save-freq", "0",
            "--no-progress-bar", "-v", "0", "--env-kwargs", "duration:2.0", "-f", str(tmp_path), "--name", "knots"]
    assert train_main(argv) == 0
    folder = tmp_path / "ppo" / "knots"
    policy = make_policy(f"ppo:{folder}")
    loaded = run_episode(policy, gym.make("SpaceManipulator-v0", duration=2.0), seed=4)
    # The same model driving the training wrappers directly.
    run = {"residual": True, "residual_expert": "rns", "residual_scale": 1.0, "action_mode": "null_knots",
           "knot_hold": 5, "null_accel_step": 0.03}
    env = env_wrapper(run)(gym.make("SpaceManipulator-v0", duration=2.0))
    model = PPO.load(folder / "model.zip")
    obs, _ = env.reset(seed=4)
    while True:
        action, _ = model.predict(policy.normalize(obs), deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    assert loaded.info["episode_torque"] == pytest.approx(info["episode_torque"], rel=1e-9)


def test_imitation_only_run_clones_the_optimal_profile_of_a_training_task(tmp_path):
    from policies.optimal import ProfileOptimizer, store_result

    cache = tmp_path / "cache.json"
    env = gym.make("SpaceManipulator-v0", task="random", duration=2.0)
    env.reset(seed=7)
    result = ProfileOptimizer(env, n_coef=4, time_budget=5.0).solve()
    store_result(str(cache), result)
    config = tmp_path / "bc.yml"
    config.write_text(
        "SpaceManipulator-v0:\n"
        "  residual: false\n  action_mode: null_accel\n  null_accel_step: 0.05\n  bc_expert: optimal\n"
        f"  bc_expert_kwargs: {{cache_path: {cache}, solve_missing: false}}\n"
        "  bc_seeds: [7]\n  bc_epochs: 300\n"
        "  normalize: {norm_obs: true, norm_reward: true}\n  policy_kwargs: {log_std_init: -2.0}\n")
    argv = ["--config", str(config), "--timesteps", "0", "--bc-warmstart", "200", "--eval-freq", "0",
            "--save-freq", "0", "--no-progress-bar", "-v", "0", "--env-kwargs", "duration:2.0", "-f", str(tmp_path),
            "--name", "bc"]
    assert train_main(argv) == 0
    meta = json.load(open(tmp_path / "ppo" / "bc" / "metadata.json"))
    assert meta["num_timesteps"] == 0 and meta["bc_episodes"] == 10  # 10 passes over the one 20-step task
    cloned = make_policy(f"ppo:{tmp_path / 'ppo' / 'bc'}")
    from evaluate.rollout import run_episode

    torque = run_episode(cloned, gym.make("SpaceManipulator-v0", task="random", duration=2.0), seed=7).info["episode_torque"]
    # The clone replays the optimum on its task: far closer to it than to pinv, where it started.
    assert result.episode_torque < 0.95 * result.pinv_torque  # 0.92 after 0.5 s, 0.79 after 3 s here
    assert abs(torque - result.episode_torque) < 0.5 * (result.pinv_torque - result.episode_torque), \
        (torque, result.episode_torque, result.pinv_torque)


@pytest.mark.parametrize("config", sorted(
    glob.glob(os.path.join(os.path.dirname(__file__), "..", "train", "configs", "**", "*.yml"), recursive=True)))
def test_every_shipped_config_resolves_to_valid_settings(config):
    import inspect

    from stable_baselines3 import PPO

    from train.config import build_parser, resolve
    from train.trainer import ACTION_MODES

    run, ppo_kwargs = resolve(build_parser().parse_args(["--config", config]))
    assert set(ppo_kwargs) <= set(inspect.signature(PPO.__init__).parameters), config
    assert run["action_mode"] in ACTION_MODES
    assert all(s < 1000 for s in run["eval_seeds"])
