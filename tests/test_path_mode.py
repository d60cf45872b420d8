"""The ``path`` action modes: the reference's bounded correction p_ref + δ (``envs.kernel.path``).

References are plain NumPy (the correction's formula, written here again) and MuJoCo's own integration; the twin and
its gradients are held to them.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401  (registers the env)
from envs import kernel
from envs.settings import EnvSettings
from envs.twin import Twin
from envs.twin_vector import TwinVectorEnv
from policies.optimal.basis import agent_step_basis

ENV = "envs:SpaceManipulator-v0"


def radius(settings: EnvSettings, t: float) -> float:
    """R(t) in plain Python: the margin, blended to the final bound over the last settle seconds (minimum jerk)."""
    tau = min(max((t - (settings.duration - settings.path_settle)) / settings.path_settle, 0.0), 1.0)
    blend = 10 * tau ** 3 - 15 * tau ** 4 + 6 * tau ** 5
    return settings.path_margin + (settings.path_final - settings.path_margin) * blend


def offsets_numpy(settings: EnvSettings, actions: np.ndarray, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """δ [ticks + 1 × 2] at every tick of an episode of path actions [n_steps × 2] and R(t) there, in NumPy."""
    n, dt = settings.n_ticks, settings.control_dt
    ux, uy = direction
    z, prev = np.zeros(2), np.zeros(2)
    deltas, radii = [], []
    for k, a in enumerate(np.clip(actions, -1, 1)):
        for i in range(n):
            t = k * settings.agent_dt + i * dt
            f = z / math.sqrt(1 + z @ z)
            deltas.append(radius(settings, t) * (f[0] * np.array([ux, uy]) + f[1] * np.array([-uy, ux])))
            radii.append(radius(settings, t))
            z = z + settings.path_rate * (prev + (a - prev) * (i + 1) / n) * dt
        prev = a
    f = z / math.sqrt(1 + z @ z)
    deltas.append(radius(settings, settings.duration) * (f[0] * np.array([ux, uy]) + f[1] * np.array([-uy, ux])))
    radii.append(radius(settings, settings.duration))
    return np.array(deltas), np.array(radii)


@pytest.fixture(scope="module")
def settings() -> EnvSettings:
    return EnvSettings(action_mode="path", task="random")


def test_no_action_leaves_the_tube(settings):
    """Property: for random, bang-bang and held-extreme path actions, |δ| < R(t) ≤ margin at every tick and
    |δ(T)| < path_final, and the kernel's δ is the formula's."""
    rng = np.random.default_rng(1)
    direction = np.array([0.6, -0.8])
    loop = kernel.loop_vector(settings)
    kinds = [rng.uniform(-1, 1, (100, 2)) for _ in range(20)]
    kinds += [np.sign(rng.normal(size=(100, 2))) for _ in range(20)]
    kinds += [np.full((100, 2), s) for s in (1.0, -1.0)] + [5.0 * rng.normal(size=(100, 2))]
    for actions in kinds:
        deltas, radii = offsets_numpy(settings, actions, direction)
        norms = np.linalg.norm(deltas, axis=1)
        assert np.all(norms < radii) and np.all(radii <= settings.path_margin + 1e-15)
        assert norms[-1] < settings.path_final
        # the kernel's ticks give the same δ
        z, prev = (0.0, 0.0), np.zeros(2)
        for k, a in enumerate(np.clip(actions, -1, 1)):
            for i in range(settings.n_ticks):
                t = k * settings.agent_dt + i * settings.control_dt
                frac = (i + 1) / settings.n_ticks
                ra, rc = kernel.path.path_rates(loop, prev[0], prev[1], a[0], a[1], frac)
                offset, _, z, _, _ = kernel.path_tick(loop, t, settings.control_dt, z[0], z[1], ra, rc, *direction)
                np.testing.assert_allclose(offset, deltas[k * settings.n_ticks + i], rtol=1e-12, atol=1e-15)
            prev = a


def test_random_actions_stay_successful_in_mujoco(settings):
    """MuJoCo: random path actions (the null speed at zero) keep the hand inside the success tube, episode by episode."""
    env = gym.make(ENV, settings=settings)
    rng = np.random.default_rng(2)
    for seed in (10_000, 10_001, 10_002):
        env.reset(seed=seed)
        for _ in range(settings.n_steps):
            action = np.zeros(5)
            action[3:] = np.sign(rng.normal(size=2))
            _, _, terminated, truncated, info = env.step(action)
            assert np.linalg.norm(info["path_offset"]) < settings.path_margin
            if terminated or truncated:
                break
        assert truncated and info["success"], info
        assert info["max_hand_error"] <= settings.success_max_error and info["final_hand_error"] < 0.01


def test_zero_path_action_is_the_card_mode_bit_for_bit():
    """The path mode with a zero path action is the default mode, bit for bit (torques, states, observations)."""
    card = gym.make(ENV, task="random").unwrapped
    path = gym.make(ENV, task="random", action_mode="path").unwrapped
    rng = np.random.default_rng(3)
    o1, _ = card.reset(seed=10_010)
    o2, _ = path.reset(seed=10_010)
    assert np.array_equal(o1, o2[:31]) and np.array_equal(o2[31:], np.zeros(4))
    for _ in range(card.settings.n_steps):
        a = rng.uniform(-0.3, 0.3, 3).astype(np.float32)
        o1, r1, _, t1, i1 = card.step(a)
        o2, r2, _, t2, i2 = path.step(np.r_[a, 0.0, 0.0].astype(np.float32))
        assert np.array_equal(o1, o2[:31]) and r1 == r2
        assert np.array_equal(card.data.qpos, path.data.qpos) and np.array_equal(card.data.qvel, path.data.qvel)
    assert t1 and t2 and i1["episode_torque"] == i2["episode_torque"]


def test_default_mode_ignores_the_path_settings():
    """The path settings change nothing outside the path modes, bit for bit, and are left out of the task keys."""
    a = gym.make(ENV).unwrapped
    b = gym.make(ENV, path_margin=0.02, path_rate=7.0, path_settle=3.0).unwrapped
    for env in (a, b):
        env.reset()
        for k in range(env.settings.n_steps):
            _, _, _, _, info = env.step(np.full(3, 0.2 * math.sin(k / 9), dtype=np.float32))
    assert a.episode_torque == b.episode_torque and np.array_equal(a.data.qpos, b.data.qpos)
    assert EnvSettings().rollout_dict() == EnvSettings(action_mode="null_speed").rollout_dict()
    assert "path_margin" not in EnvSettings().rollout_dict()


@pytest.mark.parametrize("mode", ["path", "path_along"])
def test_twin_with_the_correction_equals_mujoco(mode):
    """The twin's episode torque with δ is MuJoCo's to 1e-3 (relative), and so is its largest hand error."""
    rng = np.random.default_rng(4)
    for seed in (10_020, 10_021):
        env = gym.make(ENV, task="random", action_mode=mode).unwrapped
        env.reset(seed=seed)
        twin = Twin.from_env(env)
        n = env.settings.n_steps
        profile = np.zeros((n, twin.channels))
        profile[:, 0] = 0.3 * np.sin(np.arange(n) / 13 + seed)
        profile[:, 1:] = np.clip(np.cumsum(rng.normal(scale=0.3, size=(n, twin.channels - 1)), 0), -1, 1)
        state, task = twin.state_from_env(env)
        out = twin.rollout(task, profile[None], state)
        for k in range(n):
            action = np.zeros(env.action_space.shape)
            action[:3] = profile[k, 0] * env.null_vector() / env.settings.nu_max
            action[3:] = profile[k, 1:]
            _, _, _, _, info = env.step(action.astype(np.float32))
        assert info["success"] and out.success[0]
        assert abs(out.torque[0] / info["episode_torque"] - 1.0) < 1e-3
        assert abs(out.max_error[0] - info["max_hand_error"]) < 1e-3


@pytest.mark.parametrize("mode, limit", [("path", math.inf), ("path_along", math.inf), ("path", 20.0),
                                         ("null_speed", 20.0)])
def test_gradients_through_the_correction_match_central_differences(mode, limit):
    """The objective's forward-mode gradient, null speed and path coefficients, against central differences; under
    a torque limit with the penalty on the torque asked beyond it (the fourth weight), which must be active."""
    twin = Twin(EnvSettings(action_mode=mode, torque_limit=limit).with_tick(0.02))
    tasks = twin.tasks_from_seeds([None, 10_030])
    basis = agent_step_basis(6, twin.settings)
    rng = np.random.default_rng(5)
    x = rng.normal(scale=0.3, size=(2, 6 * twin.channels))
    weights = np.array([1e3, 0.008, 0.04] + ([0.1] if math.isfinite(limit) else []))
    if math.isfinite(limit):
        assert np.all(twin.objective(tasks, basis, x, weights, gradient=False)[2]["excess"] > 0)
    f, g, _ = twin.objective(tasks, basis, x, weights)
    h = 1e-6
    fd = np.zeros_like(x)
    for j in range(x.shape[1]):
        e = np.zeros(x.shape[1])
        e[j] = h
        fd[:, j] = (twin.objective(tasks, basis, x + e, weights, gradient=False)[0]
                    - twin.objective(tasks, basis, x - e, weights, gradient=False)[0]) / (2 * h)
    assert np.all(np.isfinite(f))
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max())


def test_vector_env_and_twin_observe_as_the_env():
    """The vector env's path observations are the twin's; the MuJoCo env's path observations follow the same rule."""
    vec = TwinVectorEnv(2, action_mode="path", task="random")
    obs, _ = vec.reset(seed=10_040)
    assert obs.shape == (2, 35) and vec.single_action_space.shape == (5,)
    for k in range(30):
        obs, _, _, _, _ = vec.step(np.tile([0.0, 0.0, 0.0, 0.8, -0.5], (2, 1)))
    twin_obs, _ = vec.twin.observe(vec.states, vec.tasks, vec.states["nu"] / vec.settings.nu_max)
    np.testing.assert_allclose(obs, twin_obs.astype(np.float32))
    z, prev = vec.states["z"][0], vec.states["zrate"][0]
    np.testing.assert_allclose(obs[0, 31:], np.r_[z / math.sqrt(1 + z @ z), prev], rtol=1e-6)
    env = gym.make(ENV, task="random", action_mode="path").unwrapped
    env.reset(seed=10_040)
    for k in range(30):
        o, *_ = env.step(np.array([0.0, 0.0, 0.0, 0.8, -0.5], dtype=np.float32))
    np.testing.assert_allclose(o[31:], obs[0, 31:], atol=1e-6)
    assert env.observation_space.shape == (35,)


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="path_final < path_margin"):
        EnvSettings(action_mode="path", path_margin=0.06)
    with pytest.raises(ValueError, match="path_final"):
        EnvSettings(action_mode="path", path_final=0.02, path_margin=0.03)
    env = gym.make(ENV, action_mode="path_along")
    env.reset()
    assert env.action_space.shape == (4,)
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        env.step(np.zeros(5))
    with pytest.raises(ValueError, match="NaN or inf"):
        env.step(np.array([0, 0, 0, np.nan]))
    with pytest.raises(ValueError, match="no torque mode"):
        TwinVectorEnv(1, action_mode="torque")


def test_mpc_path_acts_in_the_path_mode_only():
    from policies import make_policy

    policy = make_policy("mpc-path:iterations=1,first_evals=5,network=")
    with pytest.raises(ValueError, match='action_mode="path"'):
        policy.reset(gym.make(ENV))
    env = gym.make(ENV, **policy.env_kwargs)
    obs, _ = env.reset()
    policy.reset(env)
    action, _ = policy.predict(obs)
    assert action.shape == (5,) and action.dtype == np.float32


@pytest.mark.parametrize("mode, axes", [("path", 2), ("path_along", 1)])
def test_agent_action_modes_of_the_path(mode, axes):
    """The agent's "path" modes: [s, path action] → the env action [s·n, path action], their imitation target, the
    observation sizes, and the decoder's refusal of an env in another mode."""
    import torch

    from policies.action_modes import ActionDecoder, ActionSpec

    spec = ActionSpec(action_mode=mode, task_features=True)
    assert spec.agent_dim == 1 + axes and spec.env_observation_size == 35 and spec.observation_size == 43
    n = np.array([0.6, 0.0, 0.8])
    agent = np.r_[0.5, np.linspace(-2.0, 0.7, axes)]
    action, speed = spec.mode_step(agent, 0.0, n)
    np.testing.assert_allclose(action, np.r_[0.5 * n, np.clip(agent[1:], -1, 1)])
    assert speed == 0.5
    tensor, _ = spec.mode_step(torch.as_tensor(agent), torch.tensor(0.0), torch.as_tensor(n))
    np.testing.assert_allclose(tensor.numpy(), action)
    np.testing.assert_allclose(spec.imitation_target(action, 0.0, n), np.clip(agent, -1, 1))
    decoder = ActionDecoder(spec)
    with pytest.raises(ValueError, match="action_mode"):
        decoder.reset(gym.make(ENV))
    env = gym.make(ENV, action_mode=mode)
    obs, _ = env.reset()
    decoder.reset(env)
    assert decoder.observe(obs).shape == (43,)
    assert decoder.env_action(agent, obs).shape == (3 + axes,)


@pytest.mark.parametrize("spec", ["dme", "ppo-checked"])
def test_a_null_space_law_acts_in_the_path_mode_as_in_the_card_mode(spec):
    """A null-space law's episode in the path mode (a zero path action, padded by ``Policy.predict``; the agent sees
    its 31 observations, its twin check steps a path twin) is the card mode's, bit for bit."""
    from evaluate.rollout import run_episode
    from policies import make_policy

    card = run_episode(make_policy(spec), gym.make(ENV, task="random"), seed=10_050).info
    path = run_episode(make_policy(spec), gym.make(ENV, task="random", action_mode="path"), seed=10_050).info
    assert card["episode_torque"] == path["episode_torque"] and card["max_hand_error"] == path["max_hand_error"]


def test_path_board_command(tmp_path):
    """``python -m evaluate.path`` on one task: its files, mpc-path successful inside the tube, bad input exit 2."""
    import json

    from evaluate.path import main

    assert main(["--seeds", "5", "--out", str(tmp_path)]) == 2  # a validation seed is not an evaluation seed
    assert main(["--seeds", "1000", "--workers", "1", "--no-timing", "--quiet", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    rows = {r["policy"]: r for r in summary["tables"]["random"]}
    assert rows["mpc-path"]["successes"] == 1 and rows["mpc-path (along only)"]["successes"] == 1
    assert rows["mpc-path (card network)"]["successes"] == 1 and rows["ppo-path"]["successes"] == 1
    assert rows["ppo-path-checked"]["worse_than_pinv"] == 0  # pinv is one of its candidates
    assert rows["limit"]["ratio_to_limit"] == 1.0 and rows["pinv"]["ratio_to_pinv"] == 1.0
    board = json.loads((tmp_path / "board.json").read_text())
    path_rows = [r for r in board["episodes"] if r["policy"] == "mpc-path"]
    assert all(r["max_hand_error"] <= 0.05 and r["final_hand_error"] < 0.01 for r in path_rows)
    for name in ("path_motion.png", "path_hand_path.png", "summary.txt"):
        assert (tmp_path / name).stat().st_size > 0


def test_learning_curves_path_mode_lists_its_runs():
    import contextlib
    import io

    from evaluate.learning_curves import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["--mode", "path", "--runs", "/nonexistent-runs", "--commands"]) == 0
    text = out.getvalue()
    assert "ppo_path_scratch.yml" in text and "sac_path_scratch.yml" in text and "ppo_scratch.yml" not in text
