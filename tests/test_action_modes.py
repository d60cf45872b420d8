"""policies.action_modes: the one meaning of an agent action, for NumPy and batched torch alike."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from policies.action_modes import (
    MODES,
    PATH_MODES,
    SCHEMA_VERSION,
    TASK_FEATURES,
    ActionDecoder,
    ActionSpec,
    augment_observation,
    integrate_null_speed,
    ramp_to_knot,
    task_features,
)

torch.set_num_threads(1)


def _unit_rows(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    v = rng.normal(size=(*shape, 3))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("residual", [False, True])
def test_numpy_and_batched_torch_give_the_same_env_action(mode, residual):
    if residual and mode in PATH_MODES:  # the path modes have no residual, and say so
        with pytest.raises(ValueError, match="residual"):
            ActionSpec(action_mode=mode, residual=True)
        return
    spec = ActionSpec(action_mode=mode, residual=residual, residual_scale=0.7, null_accel_step=0.2, knot_hold=4)
    rng = np.random.default_rng(0)
    batch = (5, 2)
    agent = rng.uniform(-1.5, 1.5, (*batch, spec.agent_dim))
    speed = rng.uniform(-1, 1, batch)
    n = _unit_rows(rng, batch)
    expert = rng.uniform(-1, 1, (*batch, 3)) if residual else None
    action, new_speed = spec.step(agent, speed, n, phase=1, expert_action=expert)
    t = torch.as_tensor
    expert_t = None if expert is None else t(expert)
    action_t, speed_t = spec.step(t(agent), t(speed), t(n), phase=1, expert_action=expert_t)
    assert action.shape == (*batch, 3 + spec.path_axes) and isinstance(action_t, torch.Tensor)
    np.testing.assert_allclose(action_t.numpy(), action, rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.asarray(speed_t), new_speed, rtol=0, atol=1e-15)
    assert np.all(np.abs(action) <= 1.0)
    for i in np.ndindex(batch):  # a batch row is the unbatched map
        row, row_speed = spec.step(agent[i], speed[i], n[i], phase=1,
                                   expert_action=None if expert is None else expert[i])
        np.testing.assert_array_equal(row, action[i])
        assert row_speed == new_speed[i]


def test_the_mode_table():
    n = np.array([0.6, 0.0, 0.8])
    a = np.array([1.7])
    joint, _ = ActionSpec("joint").step(np.array([0.5, -2.0, 0.1]), 0.0, n)
    np.testing.assert_array_equal(joint, [0.5, -1.0, 0.1])
    action, s = ActionSpec("null_speed").step(a, 0.3, n)  # the speed is the clipped action; no memory
    assert s == 1.0 and np.allclose(action, n)
    action, s = ActionSpec("null_accel", null_accel_step=0.03).step(a, 0.5, n)
    assert s == pytest.approx(0.53) and np.allclose(action, 0.53 * n)
    assert integrate_null_speed(0.99, 1.0, 0.03) == 1.0  # s stays within ±1
    residual, _ = ActionSpec("null_speed", residual=True, residual_scale=0.5).step(
        np.array([0.4]), 0.0, n, expert_action=np.array([0.9, 0.0, -0.2]))
    np.testing.assert_allclose(residual, np.clip([0.9 + 0.2 * 0.6, 0.0, -0.2 + 0.2 * 0.8], -1, 1))
    with pytest.raises(ValueError, match="expert's action"):
        ActionSpec("joint", residual=True).step(np.zeros(3), 0.0, n)


def test_knots_ramp_linearly_and_land_on_the_knot():
    speed, start, knot, hold = 0.2, 0.2, -0.6, 5
    for p in range(hold):
        speed = ramp_to_knot(speed, knot, p, hold)
        assert speed == pytest.approx(start + (knot - start) * (p + 1) / hold, abs=1e-15)
    assert speed == knot  # exactly, at the segment's last step
    # batched, with a tensor phase per row
    s = ramp_to_knot(torch.zeros(3), torch.ones(3), torch.tensor([0, 1, 3]), 4)
    np.testing.assert_allclose(s.numpy(), [0.25, 1 / 3, 1.0])


@pytest.mark.parametrize("mode", [m for m in MODES if m != "null_spline"])  # one action per episode: no label
def test_imitation_target_inverts_the_step(mode):
    """An env action the mode can produce is reproduced by the imitation target."""
    residual = mode not in PATH_MODES  # the path modes have no residual
    spec = ActionSpec(action_mode=mode, residual=residual, residual_scale=0.5, null_accel_step=0.5)
    rng = np.random.default_rng(1)
    n = _unit_rows(rng, (8,))
    expert = rng.uniform(-0.3, 0.3, (8, 3)) if residual else None
    speed = rng.uniform(-0.2, 0.2, 8)
    agent = rng.uniform(-0.9, 0.9, (8, spec.agent_dim))
    target, _ = spec.step(agent, speed, n, phase=spec.hold - 1, expert_action=expert)
    label = spec.imitation_target(target, speed, n, expert_action=expert)
    if mode == "null_knots":  # the label is the speed reached, i.e. the knot itself at the last step
        np.testing.assert_allclose(label, agent, atol=1e-12)
    else:
        np.testing.assert_allclose(spec.step(label, speed, n, phase=0, expert_action=expert)[0], target, atol=1e-12)
    expert_t = None if expert is None else torch.as_tensor(expert)
    assert torch.allclose(spec.imitation_target(*map(torch.as_tensor, (target, speed, n)), expert_action=expert_t),
                          torch.as_tensor(label))


def test_observation_augmentation():
    obs = np.arange(31, dtype=np.float32)
    out = augment_observation(obs, 0.25)
    assert out.shape == (32,) and out.dtype == np.float32 and out[-1] == 0.25
    batched = augment_observation(torch.zeros(4, 31, dtype=torch.float64), torch.full((4,), 0.5))
    assert batched.shape == (4, 32) and batched.dtype == torch.float64 and torch.all(batched[:, -1] == 0.5)
    assert ActionSpec("null_speed").observe(obs, 0.3) is obs  # only the integrating modes show s
    assert ActionSpec("null_knots").observe(obs, 0.3).shape == (32,)


def test_policy_json_schema():
    spec = ActionSpec("null_knots", residual=True, residual_scale=1.0, expert="dme-gradient",
                      expert_kwargs={"gain": 0.2}, knot_hold=5)
    meta = spec.to_json()
    assert meta["schema_version"] == SCHEMA_VERSION == 1
    assert ActionSpec.from_json({**meta, "env_kwargs": {"duration": 2.0}, "task": "random"}) == spec
    # a file without a schema_version (e.g. results/ppo_seeds/models/*) reads as version 1
    unversioned = {"residual": True, "action_mode": "null_accel", "null_accel_step": 0.03, "env_kwargs": {},
              "task": "random", "residual_scale": 1.0, "expert": {"name": "rns"}}
    assert ActionSpec.from_json(unversioned) == ActionSpec("null_accel", residual=True, residual_scale=1.0, expert="rns")
    with pytest.raises(ValueError, match="schema_version 2, newer"):
        ActionSpec.from_json({**meta, "schema_version": 2})
    with pytest.raises(ValueError, match="unknown policy.json key"):
        ActionSpec.from_json({**meta, "action_gain": 3})
    with pytest.raises(ValueError, match="action_mode must be one of"):
        ActionSpec.from_json({**meta, "action_mode": "knots"})
    with pytest.raises(ValueError, match="knot_hold must be a positive integer"):
        ActionSpec(knot_hold=0)


def test_decoder_holds_a_knot_and_rounds_like_the_env_action():
    env = gym.make("SpaceManipulator-v0", duration=2.0)
    obs, _ = env.reset()
    decoder = ActionDecoder(ActionSpec("null_knots", knot_hold=3))
    decoder.reset(env)
    speeds = []
    for k in range(6):
        assert decoder.wants_action == (k % 3 == 0)
        action = decoder.env_action(np.array([0.9]) if decoder.wants_action else None, obs)
        assert action.dtype == np.float32
        np.testing.assert_allclose(action, np.float32(decoder.speed * env.unwrapped.null_vector()))
        speeds.append(decoder.speed)
        obs, *_ = env.step(action)
    np.testing.assert_allclose(speeds, [0.3, 0.6, 0.9, 0.9, 0.9, 0.9], atol=1e-12)
    with pytest.raises(ValueError, match="shape"):
        decoder.env_action(np.zeros(3), obs)


def test_a_bound_decoder_pickles_without_its_env():
    import pickle

    env = gym.make("SpaceManipulator-v0")
    obs, _ = env.reset()
    decoder = ActionDecoder(ActionSpec("null_accel", residual=True, expert="rns"))
    decoder.reset(env)
    expected = decoder.env_action(np.array([0.5]), obs)
    clone = pickle.loads(pickle.dumps(decoder))
    with pytest.raises(RuntimeError, match="call reset"):
        clone.env_action(np.array([0.5]), obs)
    clone.reset(env)
    np.testing.assert_array_equal(clone.env_action(np.array([0.5]), obs), expected)


# ----------------------------------------------------------------------------- what the agent sees
def test_task_features_are_cos_sin_of_the_start_and_half_the_displacement():
    q = np.array([[0.3, -1.2, 2.0], [np.pi, 0.0, -np.pi / 2]])
    d = np.array([[-1.2, 0.7], [2.0, -0.4]])
    features = task_features(q, d)
    assert features.shape == (2, TASK_FEATURES) == (2, 8)
    np.testing.assert_array_equal(features, np.hstack([np.cos(q), np.sin(q), d / 2.0]))
    torch_features = task_features(torch.as_tensor(q), torch.as_tensor(d))
    assert torch_features.dtype == torch.float64
    np.testing.assert_allclose(torch_features.numpy(), features, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(task_features(q[0], d[0]), features[0])  # unbatched


def test_dropped_observations_are_zeroed_and_the_task_appended_in_numpy_and_torch():
    spec = ActionSpec("null_accel", drop_observations=(13, 12, 8, 12), task_features=True)
    assert spec.drop_observations == (8, 12, 13)  # sorted, once each
    assert spec.observation_size == 31 + 1 + 8
    rng = np.random.default_rng(3)
    obs = rng.uniform(-2, 2, (4, 31)).astype(np.float32)
    before = obs.copy()
    speed = rng.uniform(-1, 1, 4)
    task = task_features(rng.uniform(-3, 3, (4, 3)), rng.uniform(-2, 2, (4, 2)))
    out = spec.observe(obs, speed, task)
    assert out.shape == (4, 40) and out.dtype == np.float32
    np.testing.assert_array_equal(obs, before)  # the env's observation is not written to
    assert not out[:, [8, 12, 13]].any()
    kept = [i for i in range(31) if i not in (8, 12, 13)]
    np.testing.assert_array_equal(out[:, kept], obs[:, kept])
    np.testing.assert_array_equal(out[:, 31], speed.astype(np.float32))
    np.testing.assert_array_equal(out[:, 32:], task.astype(np.float32))
    # the batched torch form (the twin's) is the same map, and keeps the tensor's dtype
    obs_t = torch.as_tensor(obs, dtype=torch.float64)
    out_t = spec.observe(obs_t, torch.as_tensor(speed), torch.as_tensor(task))
    assert out_t.dtype == torch.float64 and out_t.shape == (4, 40)
    assert torch.equal(obs_t, torch.as_tensor(before, dtype=torch.float64))
    np.testing.assert_allclose(out_t.numpy(), out, rtol=0, atol=1e-7)  # float32 rounding of s and the task
    # stateless modes: only the dropped indices and the task
    plain = ActionSpec("null_speed", drop_observations=[0], task_features=True)
    assert plain.observation_size == 39 and plain.observe(obs, None, task).shape == (4, 39)
    assert ActionSpec("null_speed", drop_observations=[0]).observe(obs[0], None).shape == (31,)
    with pytest.raises(ValueError, match="pass its task_features"):
        spec.observe(obs, speed)


@pytest.mark.parametrize("bad", [[31], [-1], [True], [1.5], ["12"]])
def test_bad_dropped_observation_indices_are_refused(bad):
    with pytest.raises(ValueError, match="drop_observations must be env observation indices 0–30"):
        ActionSpec(drop_observations=bad)


def test_a_path_agent_may_drop_the_path_observations_and_no_more():
    """The path modes' env observation has 35 entries: 31–34 may be dropped, 35 may not."""
    spec = ActionSpec("path", drop_observations=[33, 34])
    obs = np.arange(35, dtype=np.float32)[None]
    np.testing.assert_array_equal(spec.observe(obs, None)[0], np.r_[np.arange(33), 0, 0])
    with pytest.raises(ValueError, match="drop_observations must be env observation indices 0–34"):
        ActionSpec("path", drop_observations=[35])


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("task", [False, True])
def test_observation_space_holds_what_the_agent_sees(mode, task):
    env = gym.make("SpaceManipulator-v0", task="random", duration=1.0,
                   **({"action_mode": mode} if mode in PATH_MODES else {}))
    spec = ActionSpec(mode, drop_observations=(12, 13), task_features=task, spline_steps=10)  # 10 agent steps
    space = spec.observation_space(env.observation_space)
    size = spec.env_observation_size
    assert space.shape == (spec.observation_size,) and space.dtype == np.float32 and env.observation_space.shape == (size,)
    np.testing.assert_array_equal(space.low[:size], env.observation_space.low)
    np.testing.assert_array_equal(space.high[:size], env.observation_space.high)
    assert np.all(space.low[size:] == -1.0) and np.all(space.high[size:] == 1.0)  # s, cos, sin, displacement/2 m
    decoder = ActionDecoder(spec)
    for seed in (0, 1, 2):
        obs, _ = env.reset(seed=seed)
        decoder.reset(env)
        assert space.contains(decoder.observe(obs))
    # a displacement of the random tasks' largest 2 m stays within the bounds
    assert np.abs(task_features(np.zeros(3), np.array([2.0, 0.0]))).max() <= 1.0


def test_the_decoder_shows_the_bound_envs_task_and_the_twin_the_same():
    from envs.twin import Twin

    env = gym.make("SpaceManipulator-v0", task="random", duration=1.0)
    spec = ActionSpec("null_speed", task_features=True)
    decoder = ActionDecoder(spec)
    seen = []
    for seed in (5, 6):
        obs, _ = env.reset(seed=seed)
        decoder.reset(env)
        task = env.unwrapped.task
        expected = task_features(task.q0, task.target - task.start).astype(np.float32)
        np.testing.assert_array_equal(decoder.observe(obs)[31:], expected)
        for _ in range(3):  # the task, not the state: constant over the episode
            obs, *_ = env.step(decoder.env_action(np.array([0.5]), obs))
            np.testing.assert_array_equal(decoder.observe(obs)[31:], expected)
        seen.append(expected)
    assert not np.array_equal(*seen)  # a new task, new features
    # the twin's tasks of the same seeds give the same features (twin rollouts and TwinVecEnv use them)
    tasks = Twin().tasks_from_seeds([5, 6])
    np.testing.assert_allclose(task_features(tasks["q_start"], tasks["delta"]), np.array(seen), atol=1e-6)


def test_policy_json_round_trip_of_the_observation_settings():
    """The observation keys join schema version 1: every older version-1 file (without them) loads as
    before (nothing dropped, no task), and older readers refuse the new keys by name, never misread."""
    import json

    spec = ActionSpec("null_speed", drop_observations=(26, 8, 12), task_features=True)
    meta = json.loads(json.dumps(spec.to_json()))  # as written to and read from policy.json
    assert meta["schema_version"] == SCHEMA_VERSION == 1
    assert meta["drop_observations"] == [8, 12, 26] and meta["task_features"] is True
    again = ActionSpec.from_json(meta)
    assert again == spec and again.drop_observations == (8, 12, 26) and again.observation_size == 39
    older = {key: value for key, value in meta.items() if key not in ("drop_observations", "task_features")}
    assert ActionSpec.from_json(older) == ActionSpec("null_speed")
    assert ActionSpec.from_json(older).observation_size == 31
    with pytest.raises(ValueError, match="drop_observations must be env observation indices"):
        ActionSpec.from_json({**meta, "drop_observations": [40]})


def test_spline_mode_replays_the_optimums_profile_in_one_agent_step():
    """"null_spline": the agent's one action per episode is the optimum's B-spline coefficients; through the
    MuJoCo wrapper it reproduces the optimum's measured torque, and the twin's vector env agrees with it."""
    import gymnasium as gym

    from policies import make_policy
    from train.twin_vec_env import TwinVecEnv
    from train.wrappers import ActionModeWrapper

    spec = ActionSpec("null_spline")
    assert (spec.agent_dim, spec.hold) == (12, 100)
    optimal, env = make_policy("optimal"), gym.make("SpaceManipulator-v0", task="random")
    env.reset(seed=1000)
    optimal.reset(env)  # looks the task up in the shipped cache
    coefficients = np.asarray(optimal.last_result.coefficients, dtype=np.float32)
    wrapped = ActionModeWrapper(gym.make("SpaceManipulator-v0", task="random"), spec)
    wrapped.reset(seed=1000)
    _, _, terminated, truncated, info = wrapped.step(coefficients)
    assert truncated and not terminated and info["success"]
    assert info["episode_torque"] == pytest.approx(optimal.last_result.episode_torque, rel=1e-6)
    twin = TwinVecEnv(1, spec, task="random", info_keywords=("episode_torque",))
    twin.seed(1000)
    twin.reset()
    _, _, done, infos = twin.step(coefficients[None])
    assert done[0] and infos[0]["episode_torque"] == pytest.approx(info["episode_torque"], rel=2e-3)
    with pytest.raises(ValueError, match="spline_steps = 100 agent steps, but the env's episode has 20"):
        ActionModeWrapper(gym.make("SpaceManipulator-v0", duration=2.0), spec).reset()
    with pytest.raises(ValueError, match="spline_coef must be an integer of at least 4"):
        ActionSpec("null_spline", spline_coef=3)
    assert ActionSpec.from_json(spec.to_json()) == spec
