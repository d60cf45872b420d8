"""policies.action_modes: the one meaning of an agent action, for NumPy and batched torch alike."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from policies.action_modes import (
    MODES,
    SCHEMA_VERSION,
    ActionDecoder,
    ActionSpec,
    augment_observation,
    integrate_null_speed,
    ramp_to_knot,
)

torch.set_num_threads(1)


def _unit_rows(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    v = rng.normal(size=(*shape, 3))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("residual", [False, True])
def test_numpy_and_batched_torch_give_the_same_env_action(mode, residual):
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
    assert action.shape == (*batch, 3) and isinstance(action_t, torch.Tensor)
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


@pytest.mark.parametrize("mode", MODES)
def test_imitation_target_inverts_the_step(mode):
    """An env action the mode can produce is reproduced by the imitation target."""
    spec = ActionSpec(action_mode=mode, residual=True, residual_scale=0.5, null_accel_step=0.5)
    rng = np.random.default_rng(1)
    n = _unit_rows(rng, (8,))
    expert = rng.uniform(-0.3, 0.3, (8, 3))
    speed = rng.uniform(-0.2, 0.2, 8)
    agent = rng.uniform(-0.9, 0.9, (8, spec.agent_dim))
    target, _ = spec.step(agent, speed, n, phase=spec.hold - 1, expert_action=expert)
    label = spec.imitation_target(target, speed, n, expert_action=expert)
    if mode == "null_knots":  # the label is the speed reached, i.e. the knot itself at the last step
        np.testing.assert_allclose(label, agent, atol=1e-12)
    else:
        np.testing.assert_allclose(spec.step(label, speed, n, phase=0, expert_action=expert)[0], target, atol=1e-12)
    assert torch.allclose(spec.imitation_target(*map(torch.as_tensor, (target, speed, n, expert))),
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
    # the files written before the schema version (e.g. results/ppo_seeds/models/*) are version 1
    legacy = {"residual": True, "action_mode": "null_accel", "null_accel_step": 0.03, "env_kwargs": {},
              "task": "random", "residual_scale": 1.0, "expert": {"name": "rns"}}
    assert ActionSpec.from_json(legacy) == ActionSpec("null_accel", residual=True, residual_scale=1.0, expert="rns")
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
