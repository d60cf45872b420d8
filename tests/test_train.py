"""The training CLI: a tiny run, resume, Ctrl-C, bad flags and settings, wrappers, imitation."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import gymnasium as gym
import numpy as np
import pytest

from policies import DEFAULT_MODEL_DIR, ModelLoadError, PseudoInverse, make_policy
from policies.action_modes import ActionSpec
from policies.base import rollout
from train.__main__ import main as train_main
from envs.seeds import TRAINING_SEED_START
from train.config import ExpertConfig, RunConfig
from train.wrappers import ActionModeWrapper, RelativeTorqueReward

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MUJOCO_CONFIG = os.path.join(ROOT, "train", "configs", "ppo_mujoco.yml")  # PPO alone, on MuJoCo
TINY = ["--config", MUJOCO_CONFIG, "--timesteps", "128", "--n-envs", "1", "--eval-freq", "64", "--save-freq", "64", "--no-progress-bar",
        "-v", "0", "--hyperparams", "n_steps:64", "batch_size:32", "n_epochs:2",
        "--env-kwargs", "duration:2.0"]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A tiny run of the MuJoCo config in "null_knots" mode, seed 7, verbosity 0."""
    folder = tmp_path_factory.mktemp("logs")
    argv = [*TINY, "--hyperparams", "action.mode:null_knots", "action.knot_hold:5", "--seed", "7", "-f", str(folder),
            "--name", "tiny"]
    assert train_main(argv) == 0
    return os.path.join(folder, "ppo", "tiny")


def test_tiny_run_writes_a_loadable_model(tiny_run):
    for name in ("model.zip", "vecnormalize.pkl", "policy.json", "config.yml", "command.txt", "metadata.json",
                 "best/model.zip", "best/vecnormalize.pkl", "evaluations.npz"):
        assert os.path.isfile(os.path.join(tiny_run, name)), name
    meta = json.load(open(os.path.join(tiny_run, "metadata.json")))
    assert meta["num_timesteps"] >= 128 and meta["package_version"] and meta["seed"] == 7
    assert json.load(open(os.path.join(tiny_run, "policy.json")))["schema_version"] == 1
    assert any(f.endswith("_steps.zip") for f in os.listdir(os.path.join(tiny_run, "checkpoints")))
    from evaluate.rollout import run_episode

    env = gym.make("SpaceManipulator-v0", duration=2.0)
    result = run_episode(make_policy(f"ppo:{tiny_run}"), env)
    assert np.isfinite(result.info["episode_torque"])


def test_resume_uses_the_runs_own_settings_and_folder(tiny_run, tmp_path, capsys):
    """--resume RUN -n N: the run's config (mode, seed, env kwargs, verbosity), its folder, N more steps."""
    import pickle

    run = str(tmp_path / "ppo" / "tiny")
    shutil.copytree(tiny_run, run)
    before = pickle.load(open(os.path.join(run, "vecnormalize.pkl"), "rb"))
    first = json.load(open(os.path.join(run, "metadata.json")))
    evaluations = len(np.load(os.path.join(run, "evaluations.npz"))["timesteps"])
    capsys.readouterr()
    assert train_main(["--resume", run, "-n", "64", "--no-progress-bar"]) == 0
    assert sorted(os.listdir(tmp_path / "ppo")) == ["tiny"]  # no new run folder
    assert "rollout/" not in capsys.readouterr().out  # verbosity 0, from the run's config
    cfg = RunConfig.from_run_folder(run)
    assert (cfg.action.mode, cfg.action.knot_hold, cfg.run.seed, cfg.run.verbose, cfg.env.kwargs) == (
        "null_knots", 5, 7, 0, {"duration": 2.0})
    assert cfg.algo.n_timesteps == 64  # the override applied
    assert ActionSpec.from_json(json.load(open(os.path.join(run, "policy.json")))).action_mode == "null_knots"
    meta = json.load(open(os.path.join(run, "metadata.json")))
    assert meta["resumed_at_timesteps"] == first["num_timesteps"]
    assert meta["num_timesteps"] >= first["num_timesteps"] + 64 and meta["seed"] == 7
    assert meta["history"] == [first]
    assert len(open(os.path.join(run, "command.txt")).read().splitlines()) == 2
    # the evaluation log goes on from the first invocation's
    assert len(np.load(os.path.join(run, "evaluations.npz"))["timesteps"]) == evaluations + 1
    after = pickle.load(open(os.path.join(run, "vecnormalize.pkl"), "rb"))
    assert after.obs_rms.count > before.obs_rms.count  # statistics carried on, not restarted


def test_resume_refuses_flags_that_would_change_the_run(tiny_run, tmp_path, capsys):
    for flags, named in ((["--config", os.path.join(ROOT, "train", "configs", "ppo.yml")], "--config"),
                         (["--hyperparams", "learning_rate:0.1"], "--hyperparams"),
                         (["-f", str(tmp_path)], "-f/--log-folder"), (["--task", "reference"], "--task")):
        assert train_main(["--resume", tiny_run, *flags]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("python -m train: error: --resume continues the run") \
            and named in err[0], err
    assert train_main(["--resume", str(tmp_path / "nothing")]) == 2
    assert "--resume path not found" in capsys.readouterr().err
    (tmp_path / "model.zip").write_bytes(b"")
    assert train_main(["--resume", str(tmp_path / "model.zip")]) == 2
    assert "no config.yml in or above" in capsys.readouterr().err


def test_bad_flags_exit_2_with_one_line(capsys):
    for argv in (["--algo", "td3"], ["--timesteps", "many"], ["--task", "orbit"], ["--env-kwargs", "novalue"]):
        with pytest.raises(SystemExit) as exc:
            train_main(argv)
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert err.startswith("python -m train: error: ") and err.endswith("(see --help)\n")
        assert err.count("\n") == 1


@pytest.mark.parametrize("argv, message", [
    (["--hyperparams", "foo:1"], "--hyperparams: unknown key(s) 'foo'"),
    (["--env-kwargs", "nu_max:abc"], "env.kwargs: nu_max must be a positive finite number, got 'abc'"),
    (["--env-kwargs", "nu_max:-1"], "nu_max must be a positive finite number"),
    (["--hyperparams", "n_steps:abc"], "PPO hyperparameter n_steps must be a number"),
    (["--hyperparams", "action.expert:oracle"], "unknown policy 'oracle'"),
    (["--hyperparams", "action.mode:knots"], "action_mode must be one of"),
    (["--seed", "1005"], "seed must not be evaluation seeds"),
    (["--timesteps", "0"], "n_timesteps must be positive"),
    (["--hyperparams", "run.eval_seeds:1000-1009"], "eval_seeds must be validation seeds"),
    (["--config", "UNKNOWN_KEY"], "unknown key(s) 'n_timestep'"),
])
def test_bad_settings_exit_2_with_one_line_and_write_nothing(argv, message, tmp_path, capsys):
    if argv == ["--config", "UNKNOWN_KEY"]:
        (tmp_path / "typo.yml").write_text("SpaceManipulator-v0:\n  n_timestep: 100\n")
        argv = ["--config", str(tmp_path / "typo.yml")]
    logs = tmp_path / "logs"
    if "--config" not in argv:
        argv = ["--config", MUJOCO_CONFIG, *argv]  # no stages, so nothing slow runs if a check is missing
    assert train_main([*argv, "-f", str(logs), "--no-progress-bar"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("python -m train: error: ") and message in err[0], err
    assert not logs.exists()  # no stub run folder


def test_a_new_run_does_not_overwrite_an_existing_one(tiny_run, capsys):
    logs = os.path.dirname(os.path.dirname(tiny_run))
    assert train_main([*TINY, "-f", logs, "--name", "tiny"]) == 2
    assert "already holds a run; continue it with --resume" in capsys.readouterr().err


def _wait_for(path: str, process: subprocess.Popen, timeout: float = 120.0) -> None:
    deadline = time.time() + timeout
    while not os.path.exists(path):
        assert process.poll() is None, process.communicate()
        assert time.time() < deadline, f"{path} did not appear"
        time.sleep(0.2)


def test_ctrl_c_with_two_workers_saves_everything_and_exits_130(tmp_path):
    """SIGINT to the whole process group, as a terminal's Ctrl-C: the main process, both
    SubprocVecEnv workers, and the ``tee`` its output is piped through, which dies too."""
    train = [sys.executable, "-m", "train", "--config", MUJOCO_CONFIG, "-n", "1000000", "--n-envs", "2", "--eval-freq", "0", "--save-freq", "0",
             "--env-kwargs", "duration:2.0", "--hyperparams", "n_steps:64", "batch_size:64", "n_epochs:1",
             "reward.relative:0", "-f", str(tmp_path), "--name", "run"]
    line = (f"{' '.join(train)} 2> {tmp_path / 'err.txt'} | tee {tmp_path / 'out.txt'}; "
            f"echo ${{PIPESTATUS[0]}} > {tmp_path / 'status.txt'}")  # train's own exit status
    process = subprocess.Popen(["bash", "-c", line], env={**os.environ, "PYTHONPATH": ROOT, "OMP_NUM_THREADS": "1"},
                               cwd=ROOT, start_new_session=True, stdout=subprocess.DEVNULL,
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        _wait_for(str(tmp_path / "ppo" / "run" / "tb" / "PPO_1"), process)  # learning has begun
        time.sleep(2.0)
        os.killpg(process.pid, signal.SIGINT)
        process.wait(timeout=120)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    err = (tmp_path / "err.txt").read_text()
    assert (tmp_path / "status.txt").read_text().strip() == "130", err
    assert "Traceback" not in err and "Error" not in err and "Interrupted at" in err, err
    run = tmp_path / "ppo" / "run"
    meta = json.load(open(run / "metadata.json"))
    assert meta["interrupted"] and meta["num_timesteps"] > 0
    for folder in (run, run / "checkpoints" / f"interrupted_{meta['num_timesteps']}_steps"):
        for name in ("model.zip", "vecnormalize.pkl", "policy.json"):
            assert (folder / name).is_file(), folder / name
    make_policy(f"ppo:{run}")


def test_missing_or_corrupt_model_paths_give_clear_errors(tiny_run, tmp_path):
    with pytest.raises(FileNotFoundError, match="model path not found"):
        make_policy(f"ppo:{tmp_path / 'nothing'}")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "model.zip").write_bytes(b"not a zip file")
    with pytest.raises(ModelLoadError, match="not a valid SB3 model"):
        make_policy(f"ppo:{bad}")
    future = tmp_path / "future"
    shutil.copytree(tiny_run, future)
    meta = json.load(open(future / "policy.json"))
    (future / "policy.json").write_text(json.dumps({**meta, "schema_version": 2}))
    with pytest.raises(ModelLoadError, match="schema_version 2, newer than this code reads"):
        make_policy(f"ppo:{future}")
    (future / "policy.json").write_text(json.dumps({**meta, "action_mode": "null_accel"}))  # a 32-obs, 1-action model
    make_policy(f"ppo:{future}")
    (future / "policy.json").write_text(json.dumps({**meta, "action_mode": "joint"}))
    with pytest.raises(ModelLoadError, match="observation/action shapes"):
        make_policy(f"ppo:{future}")


def test_residual_with_zero_action_is_the_expert():
    base = gym.make("SpaceManipulator-v0")
    base.reset()
    expert_info = rollout(base, make_policy("dme-gradient", gain=0.2), {})
    for mode in ("joint", "null_accel"):
        spec = ActionSpec(mode, residual=True, expert="dme-gradient", expert_kwargs={"gain": 0.2})
        env = ActionModeWrapper(gym.make("SpaceManipulator-v0"), spec)
        env.reset()
        while True:
            _, _, terminated, truncated, info = env.step(np.zeros(spec.agent_dim))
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
        assert reward == pytest.approx(step_info["reward_torque"] + step_info["reward_tracking"]
                                       + step_info["reward_failure"])
        if terminated or truncated:
            break
    assert total == pytest.approx(-100.0)  # pinv's own torque ratio is 1
    class Spy(gym.Wrapper):
        def step(self, action):
            self.last_action = action
            return self.env.step(action)

    wrapped = ActionModeWrapper(Spy(gym.make("SpaceManipulator-v0")), ActionSpec("null_speed"))
    obs, _ = wrapped.reset()
    assert wrapped.action_space.shape == (1,) and obs.shape == (31,)
    n = wrapped.unwrapped.null_vector()
    wrapped.step(np.array([1.5]))
    np.testing.assert_allclose(wrapped.env.last_action, n, rtol=1e-6)  # clip(a)·n
    assert wrapped.speed == 1.0


def test_per_step_baseline_reward_is_zero_for_the_baseline_and_keeps_the_episode_ratio():
    def torque_return(policy_action, per_step: bool, residual: bool) -> tuple[float, list[float], float]:
        env = RelativeTorqueReward(gym.make("SpaceManipulator-v0", task="random"), baseline="rns", per_step=per_step)
        if residual:
            env = ActionModeWrapper(env, ActionSpec("joint", residual=True, expert="rns"))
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


def test_shipped_checkpoint_scores_its_reference_torque_through_loader_and_wrapper():
    """The shipped model replays through the loader as through the training wrapper it was
    trained in, and scores the reference torque of results/results.csv."""
    from stable_baselines3 import PPO

    from test_pins import PIN, PPO_REFERENCE_TORQUE

    from evaluate.rollout import run_episode
    from train.environments import wrap_action

    assert os.path.isfile(os.path.join(DEFAULT_MODEL_DIR, "model.zip")), "ship policies/pretrained/ppo"
    policy = make_policy("ppo")
    result = run_episode(policy, gym.make("SpaceManipulator-v0"))
    assert result.info["success"]
    assert result.info["episode_torque"] == pytest.approx(PPO_REFERENCE_TORQUE, abs=PIN)  # tests/test_pins.py
    env = wrap_action(gym.make("SpaceManipulator-v0"), RunConfig.from_run_folder(DEFAULT_MODEL_DIR))
    model = PPO.load(os.path.join(DEFAULT_MODEL_DIR, "model.zip"))
    obs, _ = env.reset()
    while True:
        action, _ = model.predict(policy.normalize(obs), deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    assert info["episode_torque"] == result.info["episode_torque"]


def test_console_help_runs():
    out = subprocess.run([sys.executable, "-m", "train", "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "--residual" in out.stdout and "--bc-warmstart" in out.stdout


def test_bc_warmstart_imitates_the_expert(tmp_path):
    config = tmp_path / "bc.yml"
    config.write_text(
        "SpaceManipulator-v0:\n"
        "  env: {normalize: {norm_obs: true, norm_reward: true}}\n"
        "  action: {residual: false, mode: null_speed}\n  expert: {policy: rns}\n"
        "  algo: {n_steps: 128, batch_size: 64, n_epochs: 1, policy_kwargs: {log_std_init: -2.0}}\n")
    argv = ["--config", str(config), "--timesteps", "128", "--eval-freq", "0", "--save-freq", "0",
            "--no-progress-bar", "-v", "0", "--env-kwargs", "duration:2.0", "-f", str(tmp_path), "--name", "bc",
            "--bc-warmstart", "400"]
    assert train_main(argv) == 0
    meta = json.load(open(tmp_path / "ppo" / "bc" / "metadata.json"))
    assert meta["bc_samples"] == 400
    # a zero-mean actor would score the targets' mean square; imitation must do far better
    assert meta["bc_final_loss"] < 0.2 * meta["bc_target_mean_square"]


@pytest.mark.parametrize("residual, expert_spec", [(False, "rns"), (True, "pinv")])
def test_imitation_targets_reproduce_the_expert(residual, expert_spec):
    def expert_torque() -> float:
        plain = gym.make("SpaceManipulator-v0", task="random")
        plain.reset(seed=11)
        task = plain.unwrapped.task
        return rollout(plain, make_policy(expert_spec), {"q0": task.q0, "target": task.target})["episode_torque"]

    # a step large enough that no label clips
    spec = ActionSpec("null_accel", residual=residual, expert="rns", residual_scale=1.0, null_accel_step=0.5)
    env = ActionModeWrapper(gym.make("SpaceManipulator-v0", task="random"), spec)
    expert = make_policy(expert_spec)
    env.reset(seed=11)
    expert.reset(env)
    while True:
        _, _, terminated, truncated, info = env.step(env.imitation_target(expert))
        if terminated or truncated:
            break
    assert info["episode_torque"] == pytest.approx(expert_torque(), rel=1e-4)


def test_knot_wrapper_ramps_the_null_speed_and_sums_the_rewards():
    env = ActionModeWrapper(gym.make("SpaceManipulator-v0", duration=2.0), ActionSpec("null_knots", knot_hold=5))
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


def test_knot_mode_model_replays_identically_through_the_loader(tiny_run):
    from stable_baselines3 import PPO

    from evaluate.rollout import run_episode
    from train.environments import wrap_action

    policy = make_policy(f"ppo:{tiny_run}")
    loaded = run_episode(policy, gym.make("SpaceManipulator-v0", duration=2.0), seed=4)
    # The same model driving the training wrappers directly.
    env = wrap_action(gym.make("SpaceManipulator-v0", duration=2.0), RunConfig.from_run_folder(tiny_run))
    model = PPO.load(os.path.join(tiny_run, "model.zip"))
    obs, _ = env.reset(seed=4)
    while True:
        action, _ = model.predict(policy.normalize(obs), deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    assert loaded.info["episode_torque"] == info["episode_torque"]


def test_imitation_only_run_clones_the_optimal_profile_of_a_training_task(tmp_path):
    from envs.seeds import TRAINING_SEED_START
    from envs.twin import Twin
    from policies.optimal import ProfileSolver, SolverConfig, measure, store_results

    seed = TRAINING_SEED_START + 1
    cache = tmp_path / "cache.json"
    env = gym.make("SpaceManipulator-v0", task="random", duration=2.0).unwrapped
    solver = ProfileSolver(Twin.from_env(env), SolverConfig(n_coef=4, restarts=4, coarse_evals=15, fine_evals=2))
    solution = solver.solve(solver.fine.tasks_from_seeds([seed]), task_seeds=[seed])[0]
    env.reset(seed=seed)
    result = measure(env, solution, seed)
    store_results(str(cache), [result])
    config = tmp_path / "bc.yml"
    config.write_text(
        "SpaceManipulator-v0:\n"
        "  env: {normalize: {norm_obs: true, norm_reward: true}}\n"
        "  action: {residual: false, mode: null_accel, null_accel_step: 0.05}\n"
        f"  expert: {{policy: optimal, policy_kwargs: {{cache_path: {cache}, solve_missing: false}}, "
        f"seeds: [{seed}], epochs: 300}}\n"
        "  algo: {policy_kwargs: {log_std_init: -2.0}}\n")
    argv = ["--config", str(config), "--timesteps", "0", "--bc-warmstart", "200", "--eval-freq", "0",
            "--save-freq", "0", "--no-progress-bar", "-v", "0", "--env-kwargs", "duration:2.0", "-f", str(tmp_path),
            "--name", "bc"]
    assert train_main(argv) == 0
    meta = json.load(open(tmp_path / "ppo" / "bc" / "metadata.json"))
    assert meta["num_timesteps"] == 0 and meta["bc_episodes"] == 10  # 10 passes over the one 20-step task
    cloned = make_policy(f"ppo:{tmp_path / 'ppo' / 'bc'}")
    from evaluate.rollout import run_episode

    env = gym.make("SpaceManipulator-v0", task="random", duration=2.0)
    torque = run_episode(cloned, env, seed=seed).info["episode_torque"]
    # The clone replays the optimum on its task: far closer to it than to pinv, where it started
    # (seen: optimum 439 N·m·s = 0.63 × pinv, clone 461; on seed 10007, whose optimum (0.60 × pinv)
    # saturates the bound, the clone closes only 47% of the gap).
    assert result.episode_torque < 0.8 * result.pinv_torque
    assert abs(torque - result.episode_torque) < 0.5 * (result.pinv_torque - result.episode_torque), \
        (torque, result.episode_torque, result.pinv_torque)


def test_run_config_has_one_default_per_key_and_refuses_unknown_keys(tmp_path):
    spec = ActionSpec()
    cfg = RunConfig()
    assert cfg.action_spec() == spec  # the action defaults are ActionSpec's, wherever they are read
    assert (cfg.action.residual_scale, cfg.action.null_accel_step, cfg.action.knot_hold) == (
        spec.residual_scale, spec.null_accel_step, spec.knot_hold)
    with pytest.raises(ValueError, match="unknown key\\(s\\) 'residual_scal'"):
        RunConfig.from_block({"residual_scal": 1.0})
    with pytest.raises(ValueError, match="action: unknown setting\\(s\\) 'residual_scal'"):
        RunConfig.from_block({"action": {"residual_scal": 1.0}})
    with pytest.raises(ValueError, match="unknown section 'actions'"):
        RunConfig.from_block({"actions.mode": "joint"})
    with pytest.raises(ValueError, match="env.n_envs must be an integer, got 'two'"):
        RunConfig.from_block({"env": {"n_envs": "two"}})
    dotted = RunConfig.from_block({"expert.seeds": "10000-10002", "action.residual_scale": 1})
    assert dotted.expert.seeds == [10000, 10001, 10002] and dotted.action.residual_scale == 1.0
    with pytest.raises(ValueError, match="expert.seeds must not be evaluation seeds"):
        RunConfig(expert=ExpertConfig(seeds=[998, 999, 1000]))
    # DAgger's learning rate and the expert's first training seed are settings of the config
    assert cfg.dagger.learning_rate == pytest.approx(cfg.clone.learning_rate / 3)
    assert cfg.training_seed_start == TRAINING_SEED_START + cfg.run.seed
    # a run folder's config.yml reads back as the same settings, with the algorithm's kwargs apart
    cfg = RunConfig.from_block({"action": {"mode": "null_speed"}, "run.seed": 3, "n_steps": 64})
    cfg.save(str(tmp_path))
    again = RunConfig.from_run_folder(str(tmp_path))
    assert again == cfg and again.algo.kwargs == {"n_steps": 64} and again.run.seed == 3


# ----------------------------------------------------------------------------- trainer callbacks
def test_critic_warmup_holds_the_actor_for_its_rollouts_then_lets_it_move():
    """CriticWarmup(2): the actor's weights and log σ are those PPO started with through the first two
    updates, while the critic learns; from the third update on the actor moves too."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback

    from train.trainer import CriticWarmup
    from train.twin_vec_env import TwinVecEnv

    class Snapshots(BaseCallback):
        """The weights before every rollout (after 0, 1, 2, … updates) and at the end."""

        def __init__(self) -> None:
            super().__init__()
            self.actor: list[list[torch.Tensor]] = []
            self.critic: list[list[torch.Tensor]] = []

        def _take(self) -> None:
            policy = self.model.policy
            self.actor.append([p.detach().clone() for p in (*policy.mlp_extractor.policy_net.parameters(),
                                                            *policy.action_net.parameters(), policy.log_std)])
            self.critic.append([p.detach().clone() for p in (*policy.mlp_extractor.value_net.parameters(),
                                                             *policy.value_net.parameters())])

        def _on_rollout_start(self) -> None:
            self._take()

        def _on_training_end(self) -> None:
            self._take()

        def _on_step(self) -> bool:
            return True

    venv = TwinVecEnv(2, ActionSpec(action_mode="null_speed"), task="random", duration=0.5)
    model = PPO("MlpPolicy", venv, n_steps=8, batch_size=16, n_epochs=2, learning_rate=1e-3, seed=0, verbose=0)
    warmup, snapshots = CriticWarmup(2), Snapshots()
    model.learn(total_timesteps=4 * 16, callback=[warmup, snapshots])  # 4 rollouts, 4 updates
    same = lambda a, b: all(torch.equal(x, y) for x, y in zip(a, b))  # noqa: E731
    assert len(snapshots.actor) == 5  # before rollouts 1–4, and after update 4
    assert same(snapshots.actor[0], snapshots.actor[1]) and same(snapshots.actor[0], snapshots.actor[2])
    assert not same(snapshots.actor[2], snapshots.actor[3]) and not same(snapshots.actor[3], snapshots.actor[4])
    assert not same(snapshots.critic[0], snapshots.critic[1])  # the critic learns from the first update on
    assert all(p.requires_grad for p in model.policy.parameters())


def test_a_run_shorter_than_eval_freq_still_evaluates_its_start_and_saves_best(tmp_path):
    """EvalFromStart: one evaluation before the first rollout, at 0 steps, so best/ is the agent PPO
    started from (what earlier stages made), even when no evaluation falls due during the run."""
    from stable_baselines3 import PPO

    argv = ["--config", MUJOCO_CONFIG, "--timesteps", "32", "--n-envs", "2", "--eval-freq", "1000", "--save-freq", "0", "--no-progress-bar",
            "-v", "0", "-f", str(tmp_path), "--name", "short", "--env-kwargs", "duration:0.5",
            "--hyperparams", "env.vec_env:twin", "action.residual:false", "reward.relative:0", "action.mode:null_speed",
            "n_steps:16", "batch_size:16", "n_epochs:1", "run.eval_seeds:900-901", "algo.critic_warmup:1"]
    assert train_main(argv) == 0
    folder = tmp_path / "ppo" / "short"
    with np.load(folder / "evaluations.npz") as log:
        assert log["timesteps"].tolist() == [0] and log["results"].shape == (1, 2)
    assert PPO.load(folder / "best" / "model.zip").num_timesteps == 0
    assert PPO.load(folder / "model.zip").num_timesteps == 32
    assert (folder / "best" / "vecnormalize.pkl").is_file() and (folder / "best" / "policy.json").is_file()


def test_minus_n_states_the_steps_it_trains_in_its_output_and_metadata(tmp_path, capsys):
    """-n 100 on the PPO-only config (2 envs × n_steps 1000 per rollout): one line says the run trains
    2,000 env steps, and metadata.json and the model agree."""
    argv = ["--config", MUJOCO_CONFIG, "-n", "100", "--eval-freq", "0", "--save-freq", "0", "--no-progress-bar",
            "-v", "0", "-f", str(tmp_path), "--name", "n100", "--env-kwargs", "duration:1.0"]
    assert train_main(argv) == 0
    out = capsys.readouterr().out
    assert "-n 100: PPO collects 2,000 env steps at a time (n_steps × n_envs), so this run trains 2,000 env steps" in out
    meta = json.load(open(tmp_path / "ppo" / "n100" / "metadata.json"))
    assert meta["requested_timesteps"] == 100 and meta["planned_timesteps"] == meta["num_timesteps"] == 2000
