"""envs.twin_vector.TwinVectorEnv and its SB3 adapter: the MuJoCo env's observations, rewards,
task draws and episode ends on the batched twin.

The twin tracks q_d ideally, while MuJoCo's computed-torque loop lags it by ~1e-5 rad and
~5e-4 rad/s. Observations that see that lag agree only to the lag's size (tolerances below,
about 5× the worst seen on 24 validation tasks); the rest agree to float32 rounding. The DME
features themselves are checked at identical states to 1e-9 (one kernel computes both).
"""

from __future__ import annotations

import os

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from envs.space_manipulator import SpaceManipulatorEnv
from envs.seeds import VALIDATION_SEEDS
from envs.twin import Twin
from envs.twin_vector import TwinVectorEnv

#: (observation indices, largest |twin − MuJoCo| in observation units, why).
OBS_TOLERANCES = [
    (slice(0, 8), 1e-4, "cos/sin of q0, q: angles differ by the tracking lag, ~1e-5 rad"),
    (slice(8, 11), 3e-3, "q̇: the twin's is q̇_d, MuJoCo's lags it by up to ~5e-4 rad/s"),
    (slice(11, 12), 1e-6, "phase: the same clock"),
    (slice(12, 14), 2e-3, "hand error /0.05 m: ideal tracking, 2e-3 is 0.1 mm"),
    (slice(14, 16), 1e-6, "reference velocity: the same task and clock"),
    (slice(16, 18), 1e-4, "remaining displacement /2 m: the hand position to ~2e-5 m"),
    (slice(18, 20), 1e-6, "direction of motion: the same task"),
    (slice(20, 23), 2e-4, "sin 2δ, cos 2δ, log(λmax/λmin)/5: functions of q, lag-sized"),
    (slice(23, 26), 1e-4, "null vector n: a function of q"),
    (slice(26, 27), 3e-3, "nᵀq̇: sees the q̇ lag"),
    (slice(27, 28), 5e-4, "∂α/∂s: a function of q (and its derivative), lag-sized"),
    (slice(28, 31), 1e-6, "previous action: the same action"),
]
SEEDS = [VALIDATION_SEEDS[11], VALIDATION_SEEDS[222], VALIDATION_SEEDS[333]]


def _mujoco_envs(seeds: list[int], **kwargs) -> tuple[list[SpaceManipulatorEnv], np.ndarray]:
    envs_ = [SpaceManipulatorEnv(task="random", **kwargs) for _ in seeds]
    obs = np.array([e.reset(seed=s)[0] for e, s in zip(envs_, seeds)])
    return envs_, obs


# ----------------------------------------------------------------------------- the same state
def test_observations_equal_the_envs_at_the_same_states():
    """At MuJoCo states set by hand (zero momentum, the twin's q̇_d = MuJoCo's q̇), the twin's 31
    observations (DME features of eqs. 7–19 included) are the env's, a nearly stretched arm (the
    damped J*⁺, σ_min < SINGULAR_SIGMA) among them."""
    from conftest import set_state

    env = SpaceManipulatorEnv()
    env.reset(seed=0)
    twin = Twin.from_env(env)
    rng = np.random.default_rng(1)
    q = rng.uniform(-np.pi, np.pi, (12, 3))
    q[0] = [0.0, 0.02, -0.01]
    for i, qi in enumerate(q):
        set_state(env, qi, rng.uniform(-0.5, 0.5, 3), base_pose=np.r_[0.3, -0.2, rng.uniform(-np.pi, np.pi)])
        env.prev_action = rng.uniform(-1, 1, 3)
        obs = env._get_obs()
        state, task = twin.state_from_env(env)
        state["q"], state["qd"] = env.data.qpos[3:], env.data.qvel[3:]
        got, deviation = twin.observe(state, task, env.prev_action[None])
        np.testing.assert_allclose(got[0], obs, rtol=1e-6, atol=1e-9, err_msg=str(i))
        assert deviation[0] == pytest.approx(env._last_deviation, abs=1e-12)
    assert abs(obs[27]) > 0.0


# ----------------------------------------------------------------------------- vs MuJoCo
def test_observations_and_rewards_follow_the_mujoco_env():
    """Validation tasks, zero and random null-space actions, whole episodes: every step's
    observation groups within OBS_TOLERANCES, rewards, episode ends and summaries."""
    rng = np.random.default_rng(5)
    seeds = SEEDS + SEEDS  # rows 0–2 zero action, 3–5 random ν (the env projects it into the null space)
    B = len(seeds)
    venv = TwinVectorEnv(B, task="random", autoreset_mode=AutoresetMode.DISABLED)
    obs_t, info_t = venv.reset(seed=seeds)
    envs_, obs_m = _mujoco_envs(seeds)
    np.testing.assert_allclose(info_t["task_target"], [e.task.target for e in envs_], atol=1e-12)
    np.testing.assert_allclose(obs_t, obs_m, atol=1e-6)  # at rest: the same state
    worst = np.zeros(31)
    for step in range(100):
        action = np.zeros((B, 3), dtype=np.float32)
        action[3:] = rng.uniform(-0.5, 0.5, (3, 3))
        obs_t, reward_t, term_t, trunc_t, info_t = venv.step(action)
        results = [e.step(a) for e, a in zip(envs_, action)]
        obs_m = np.array([r[0] for r in results])
        info_m = [r[4] for r in results]
        np.testing.assert_array_equal(term_t, [r[2] for r in results])
        np.testing.assert_array_equal(trunc_t, [r[3] for r in results])
        worst = np.maximum(worst, np.abs(obs_t - obs_m).max(axis=0))
        # per-step torque: within 1% of the task's mean step torque so far (worst seen 0.33%, with ν
        # jumping at every step; the episode sums agree to < 1e-3); tracking: ~2e-7 seen
        mean_step = np.array([e.episode_torque for e in envs_]) / (step + 1)
        torque_m = np.array([i["reward_torque"] for i in info_m])
        assert np.all(np.abs(info_t["reward_torque"] - torque_m) <= 1e-2 * mean_step), step
        np.testing.assert_allclose(info_t["reward_tracking"], [i["reward_tracking"] for i in info_m], atol=1e-5)
        np.testing.assert_array_equal(info_t["reward_failure"], [i["reward_failure"] for i in info_m])
        assert np.all(np.abs(reward_t - [r[1] for r in results]) <= 1e-2 * mean_step + 1e-5), step
        np.testing.assert_allclose(info_t["dme_deviation"], [i["dme_deviation"] for i in info_m], atol=1e-4)
    for group, tolerance, why in OBS_TOLERANCES:
        assert worst[group].max() <= tolerance, (why, worst[group])
    assert trunc_t.all() and info_t["_episode_torque"].all()
    np.testing.assert_array_equal(info_t["success"], [i["success"] for i in info_m])
    assert info_t["success"].all()
    episode_m = np.array([i["episode_torque"] for i in info_m])
    np.testing.assert_allclose(info_t["episode_torque"], episode_m, rtol=1e-3)
    for key, atol in (("final_hand_error", 1e-4), ("max_hand_error", 1e-4), ("base_attitude_change", 1e-5),
                      ("mean_dme_deviation", 1e-5)):
        np.testing.assert_allclose(info_t[key], [i[key] for i in info_m], atol=atol, err_msg=key)
    assert np.abs(info_t["base_attitude_change"]).max() > 1e-3  # the base did turn


def test_divergence_ends_the_episode_as_the_env():
    """A tiny divergence_error: terminated, zero observation, NaN hand error, the failure penalty."""
    kwargs = dict(divergence_error=1e-4, duration=1.0)
    venv = TwinVectorEnv(2, task="random", **kwargs)
    venv.reset(seed=SEEDS[:2])
    envs_, _ = _mujoco_envs(SEEDS[:2], **kwargs)
    action = np.full((2, 3), 0.9, dtype=np.float32)
    for _ in range(10):
        obs, reward, terminated, truncated, info = venv.step(action)
        results = [e.step(a) for e, a in zip(envs_, action)]
        np.testing.assert_array_equal(terminated, [r[2] for r in results])
        if terminated.all():
            break
    assert terminated.all() and not truncated.any() and info["diverged"].all()
    assert not obs.any() and np.isnan(info["hand_error"]).all() and not info["success"].any()
    np.testing.assert_allclose(reward, [r[1] for r in results], rtol=1e-2)
    assert (info["reward_failure"] == -20.0).all()


# ----------------------------------------------------------------------------- seeding, resets
def test_seeding_reproduces_the_env_task_draws():
    """Sub-env i of reset(seed=s) meets the tasks of a MuJoCo env reset(seed=s + i), then reset()."""
    s, B, episodes = VALIDATION_SEEDS[40], 3, 3
    venv = TwinVectorEnv(B, task="random", duration=0.1)
    _, info = venv.reset(seed=s)
    drawn = [[info["q0"][i]] for i in range(B)]
    zero = np.zeros((B, 3), dtype=np.float32)
    for _ in range(episodes - 1):
        venv.step(zero)  # one-step episodes: this one ends them
        _, _, _, _, info = venv.step(zero)  # NEXT_STEP: the autoreset draws the next tasks
        assert info["_q0"].all()
        for i in range(B):
            drawn[i].append(info["q0"][i])
    for i in range(B):
        env = SpaceManipulatorEnv(task="random", duration=0.1)
        expected = [env.reset(seed=s + i)[1]["q0"]] + [env.reset()[1]["q0"] for _ in range(episodes - 1)]
        np.testing.assert_array_equal(np.array(drawn[i]), np.array(expected))
    # a list of seeds, and the reference task
    _, info = venv.reset(seed=[7, None, 9])
    np.testing.assert_array_equal(info["q0"][[0, 2]], [SpaceManipulatorEnv(task="random").reset(seed=k)[1]["q0"]
                                                       for k in (7, 9)])
    reference = TwinVectorEnv(2)
    _, info = reference.reset(seed=1)
    np.testing.assert_allclose(info["task_target"], [SpaceManipulatorEnv().reset()[1]["task_target"]] * 2, atol=1e-12)


def test_autoreset_modes():
    """NEXT_STEP, SAME_STEP and DISABLED (Gymnasium 1.x semantics) on two-step episodes."""
    zero = np.zeros((2, 3), dtype=np.float32)
    kwargs = dict(num_envs=2, task="random", duration=0.2)

    venv = TwinVectorEnv(**kwargs)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    first, _ = venv.reset(seed=3)
    venv.step(zero)
    obs, reward, terminated, truncated, info = venv.step(zero)
    assert truncated.all() and info["_episode_torque"].all() and info["_success"].all()
    obs, reward, terminated, truncated, info = venv.step(np.ones((2, 3), dtype=np.float32))  # ignored: resets
    assert not (terminated | truncated).any() and (reward == 0).all()
    assert obs[:, 11].max() == 0.0 and not obs[:, 28:].any()  # phase 0, no previous action
    assert info["_q0"].all() and not info["_torque_integral"].any()
    assert not np.array_equal(obs, first)  # new tasks

    venv = TwinVectorEnv(**kwargs, autoreset_mode="SameStep")
    venv.reset(seed=3)
    venv.step(zero)
    obs, reward, terminated, truncated, info = venv.step(zero)
    assert truncated.all() and info["_final_obs"].all() and info["_final_info"].all()
    assert info["final_obs"][0][11] == pytest.approx(1.0) and obs[0, 11] == 0.0  # last obs vs the new episode's
    assert info["final_info"]["_success"].all() and info["final_info"]["_episode_torque"].all()
    assert info["_q0"].all() and not info["_torque_integral"].any()
    assert (reward < 0).all()
    _, _, _, truncated, info = venv.step(zero)  # the new episodes run
    assert not truncated.any() and info["_torque_integral"].all() and "final_obs" not in info

    venv = TwinVectorEnv(**kwargs, autoreset_mode=AutoresetMode.DISABLED)
    venv.reset(seed=3)
    venv.step(zero)
    venv.step(zero)
    with pytest.raises(RuntimeError, match="have ended"):
        venv.step(zero)
    mask = np.array([True, False])
    obs, info = venv.reset(options={"reset_mask": mask})
    assert info["_q0"].tolist() == [True, False] and obs[0, 11] == 0.0 and obs[1, 11] == pytest.approx(1.0)
    _, _, _, truncated, info = venv.step_rows(zero, mask)
    assert not truncated.any() and info["_torque_integral"].tolist() == [True, False]


def test_make_vec_returns_the_twin_vector_env():
    venv = gym.make_vec("envs:SpaceManipulator-v0", num_envs=3, vectorization_mode="vector_entry_point",
                        task="random", duration=1.0)
    assert isinstance(venv, TwinVectorEnv) and venv.num_envs == 3 and venv.settings.duration == 1.0
    assert venv.observation_space.shape == (3, 31) and venv.action_space.shape == (3, 3)
    obs, _ = venv.reset(seed=0)
    assert obs.dtype == np.float32 and venv.observation_space.contains(obs)
    assert venv.spec.id == "SpaceManipulator-v0"
    sync = gym.make_vec("envs:SpaceManipulator-v0", num_envs=2, vectorization_mode="sync")
    assert isinstance(sync, gym.vector.SyncVectorEnv)
    sync.close()


@pytest.mark.parametrize("kwargs, error, match", [
    ({"duration": -1.0}, ValueError, "duration must be a positive finite number"),
    ({"num_envs": 0}, ValueError, "num_envs must be a positive integer"),
    ({"autoreset_mode": "Sometimes"}, ValueError, "autoreset_mode must be one of"),
    ({"render_mode": "rgb_array"}, ValueError, "does not render"),
    ({"task": "hard"}, ValueError, "unknown task"),
])
def test_bad_settings_are_refused(kwargs, error, match):
    with pytest.raises(error, match=match):
        TwinVectorEnv(**kwargs)


def test_bad_actions_and_options_are_refused():
    venv = TwinVectorEnv(2, duration=1.0)
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.zeros((2, 3)))
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"sub-env\(s\) \[1\] contain NaN"):
        venv.step(np.array([[0.0, 0, 0], [np.nan, 0, 0]]))
    with pytest.raises(ValueError, match=r"shape \(2, 3\)"):
        venv.step(np.zeros(3))
    with pytest.raises(ValueError, match="unknown reset option"):
        venv.reset(options={"q0": [0.1, 0.2, 0.3]})
    with pytest.raises(ValueError, match="at least one"):
        venv.reset(options={"reset_mask": np.zeros(2, dtype=bool)})
    _, _, _, _, info = venv.step(np.full((2, 3), 3.0))
    assert info["action_clipped"].all() and (info["nu"] == 1.0).all()


# ----------------------------------------------------------------------------- SB3 adapter
def test_sb3_adapter_follows_the_action_mode_wrapper():
    """null_accel through TwinVecEnv vs ActionModeWrapper on MuJoCo: agent observations (s appended),
    rewards, dones, terminal_observation and TimeLimit.truncated at the episode's end."""
    from policies.action_modes import ActionSpec
    from train.twin_vec_env import TwinVecEnv
    from train.wrappers import ActionModeWrapper

    spec = ActionSpec(action_mode="null_accel", null_accel_step=0.2)
    seeds, kwargs = SEEDS[:2], dict(duration=2.0)
    venv = TwinVecEnv(2, spec, task="random", **kwargs)
    venv.seed(seeds[0])
    obs = venv.reset()
    wrapped = [ActionModeWrapper(gym.make("SpaceManipulator-v0", task="random", **kwargs), spec) for _ in seeds]
    obs_m = np.array([w.reset(seed=s)[0] for w, s in zip(wrapped, [seeds[0], seeds[0] + 1])])
    assert obs.shape == (2, 32) and obs.dtype == np.float32 and venv.observation_space.contains(obs[0])
    np.testing.assert_allclose(obs, obs_m, atol=1e-6)
    rng = np.random.default_rng(2)
    for step in range(20):
        action = rng.uniform(-1, 1, (2, 1)).astype(np.float32)
        obs, reward, done, infos = venv.step(action)
        results = [w.step(a) for w, a in zip(wrapped, action)]
        assert reward.dtype == np.float32 and done.dtype == bool and len(infos) == 2
        np.testing.assert_array_equal(done, [r[2] or r[3] for r in results])
        np.testing.assert_allclose(reward, [r[1] for r in results], rtol=1e-2)  # as the per-step torque above
        if not done.any():
            np.testing.assert_allclose(obs[:, 31], [w.speed for w in wrapped], atol=1e-7)  # s: exact
            np.testing.assert_allclose(obs[:, :8], np.array([r[0] for r in results])[:, :8], atol=1e-4)
    assert done.all() and step == 19
    for info, result in zip(infos, results):
        terminal = info["terminal_observation"]
        assert terminal.shape == (32,) and terminal[11] == pytest.approx(1.0)
        np.testing.assert_allclose(terminal[:8], result[0][:8], atol=1e-4)
        assert info["TimeLimit.truncated"] and info["success"] == result[4]["success"]
        assert info["episode_torque"] == pytest.approx(result[4]["episode_torque"], rel=1e-3)
    assert obs[:, 11].max() == 0.0 and not obs[:, 31].any()  # reset: the new episodes, s = 0
    assert venv.get_attr("num_envs") == [2, 2] and venv.env_is_wrapped(gym.Wrapper) == [False, False]


def test_sb3_adapter_refuses_residual_and_trains_ppo():
    """A residual mode is refused; PPO learns a few hundred env steps through VecNormalize, with
    Monitor-style episodes logged and finite statistics (VecCheckNan would raise)."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecCheckNan, VecNormalize

    from policies.action_modes import ActionSpec
    from train.twin_vec_env import TwinVecEnv

    with pytest.raises(ValueError, match="residual"):
        TwinVecEnv(2, ActionSpec(action_mode="null_speed", residual=True))
    with pytest.raises(ValueError, match="not episode-summary keys"):
        TwinVecEnv(2, info_keywords=("torque",))
    venv = TwinVecEnv(4, ActionSpec(action_mode="null_knots", knot_hold=2), task="random",
                      duration=0.4, info_keywords=("episode_torque", "success"))
    model = PPO("MlpPolicy", VecCheckNan(VecNormalize(venv), raise_exception=True), n_steps=8, batch_size=16,
                n_epochs=1, seed=0, verbose=0)
    model.learn(total_timesteps=128)  # 256 env steps
    assert model.num_timesteps >= 128
    episodes = list(model.ep_info_buffer)
    assert len(episodes) >= 16 and all(e["l"] == 2 and e["r"] < 0 and "episode_torque" in e for e in episodes)


def test_python_m_train_runs_on_the_twin(tmp_path):
    """``python -m train --hyperparams vec_env:twin``: PPO on the twin, EvalCallback on MuJoCo (their
    VecNormalize statistics synced), a saved run; what the twin cannot run is refused (exit 2)."""
    import yaml

    from train.__main__ import main as train_main
    from train.config import RunConfig

    mujoco_config = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "train", "configs",
                                 "ppo_mujoco.yml")  # PPO alone, no stages
    argv = ["--config", mujoco_config, "--timesteps", "64", "--n-envs", "2", "--eval-freq", "32", "--save-freq", "0", "--no-progress-bar",
            "-v", "0", "--seed", "3", "-f", str(tmp_path), "--name", "twin", "--env-kwargs", "duration:1.0",
            "--hyperparams", "env.vec_env:twin", "action.residual:false", "reward.relative:0", "action.mode:null_accel",
            "n_steps:16", "batch_size:16", "n_epochs:1", "run.eval_seeds:900-901"]
    assert train_main(argv) == 0
    folder = tmp_path / "ppo" / "twin"
    assert (folder / "model.zip").is_file() and (folder / "best" / "model.zip").is_file()
    assert yaml.safe_load(open(folder / "config.yml"))["SpaceManipulator-v0"]["env"]["vec_env"] == "twin"
    assert train_main(["--config", mujoco_config, "--hyperparams", "env.vec_env:twin", "-f", str(tmp_path), "--name",
                       "refused"]) == 2  # residual
    with pytest.raises(ValueError, match="vec_env must be one of"):
        RunConfig.from_block({"env": {"vec_env": "gpu"}})
    # a seed is a task: training env i starts from training task 10000 + run.seed + i, whatever n_envs
    from envs.seeds import TRAINING_SEED_START
    from train.environments import make_train_env

    cfg = RunConfig.from_block({"run": {"seed": 900}, "env": {"n_envs": 256, "vec_env": "twin", "task": "random"},
                                "action": {"mode": "null_speed"}})
    venv = make_train_env(cfg)
    venv.reset()
    first = venv.twin_env.tasks["q_start"][[0, 255]]
    venv.close()
    env = gym.make("SpaceManipulator-v0", task="random")
    for row, i in zip(first, (0, 255)):
        env.reset(seed=TRAINING_SEED_START + 900 + i)
        np.testing.assert_allclose(row, env.unwrapped.task.q0)


def test_relative_reward_is_the_episodes_torque_over_the_twins_pinv_torque():
    """relative_reward = c: the torque term sums to −c × episode torque / τ_pinv over each episode, τ_pinv
    the task's zero-action torque on the twin at a 50 ms tick (a new one after each reset); tracking and
    failure terms are the env's own. c = 0 leaves the env's reward as it is."""
    import dataclasses

    from policies.action_modes import ActionSpec
    from train.twin_vec_env import TwinVecEnv

    spec, kwargs, c, B = ActionSpec(action_mode="null_speed"), dict(duration=1.0), 2.5, 3
    relative = TwinVecEnv(B, spec, task="random", relative_reward=c, **kwargs)
    plain = TwinVecEnv(B, spec, task="random", **kwargs)
    direct = TwinVectorEnv(B, task="random", autoreset_mode=AutoresetMode.DISABLED, **kwargs)
    for venv in (relative, plain):
        venv.seed(SEEDS[0])
        venv.reset()
    direct.reset(seed=SEEDS[0])
    twin = Twin(dataclasses.replace(direct.settings, control_dt=0.05))  # 2 ticks per 100 ms agent step

    def pinv_torque() -> np.ndarray:
        return twin.rollout(direct.tasks, np.zeros((B, twin.n_steps))).torque

    expected_pinv = pinv_torque()
    np.testing.assert_array_equal(relative.pinv_torque, expected_pinv)
    assert np.all(expected_pinv > 1.0)
    rng = np.random.default_rng(0)
    sums = np.zeros(B)
    for episode in range(2):
        for step in range(10):
            action = rng.uniform(-0.3, 0.3, (B, 1)).astype(np.float32)
            _, reward_r, done_r, infos_r = relative.step(action)
            _, reward_p, done_p, infos_p = plain.step(action)
            obs_d, reward_d, term_d, trunc_d, info_d = direct.step(
                (action.astype(np.float64) * direct.null_vector()).astype(np.float32))
            np.testing.assert_array_equal(reward_p, reward_d.astype(np.float32))  # c = 0: the env's reward
            np.testing.assert_array_equal(done_r, done_p)
            torque_r = np.array([i["reward_torque"] for i in infos_r])
            np.testing.assert_allclose(torque_r, -c * info_d["torque_integral"] / expected_pinv, rtol=1e-12)
            # only the torque term changed
            for key in ("reward_tracking", "reward_failure"):
                assert [i[key] for i in infos_r] == [i[key] for i in infos_p], key
            others = np.array([i["reward_tracking"] + i["reward_failure"] for i in infos_r])
            np.testing.assert_allclose(reward_r, torque_r + others, rtol=1e-6, atol=1e-7)  # float32 rewards
            sums += torque_r
        assert done_r.all() and (term_d | trunc_d).all()
        episode_torque = np.array([i["episode_torque"] for i in infos_r])
        np.testing.assert_allclose(sums, -c * episode_torque / expected_pinv, rtol=1e-9)
        sums[:] = 0.0
        direct.reset(options={"reset_mask": np.ones(B, dtype=bool)})  # the next tasks, as the adapter drew them
        np.testing.assert_array_equal(direct.tasks, relative.twin_env.tasks)
        expected_pinv = pinv_torque()
        np.testing.assert_array_equal(relative.pinv_torque, expected_pinv)
    with pytest.raises(ValueError, match="relative_reward must be a non-negative number"):
        TwinVecEnv(1, spec, relative_reward=-1.0)
