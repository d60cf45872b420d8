"""A trained SB3 actor in the twin (policies.twin_rollout): the twin rollout is the MuJoCo episode of the
same saved model, through the same observations, normalization and action mode."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from envs.settings import EnvSettings
from envs.twin import Twin
from policies.learned import LearnedPolicy
from policies.twin_rollout import ObservationNormalizer, actor_mean, policy_rollout
from train.config import RunConfig
from train.imitation import normalizer_of
from train.run_folder import save_agent
from train.wrappers import ActionModeWrapper

#: The shipped config's view: the null speed, without hand error, joint rates, nᵀq̇ and previous action, with the task.
DROPPED = [8, 9, 10, 12, 13, 26, 28, 29, 30]
SEEDS = [3, 4]  # validation tasks


def _model(duration: float, constant: float | None = None, seed: int = 0) -> tuple[PPO, RunConfig]:
    """A PPO never trained: random weights and VecNormalize statistics (or, with ``constant``, an
    actor whose mean is that constant: zero action_net weights, bias = constant)."""
    cfg = RunConfig.from_block({"action": {"mode": "null_speed", "drop_observations": DROPPED, "task_features": True},
                                "env": {"kwargs": {"duration": duration}}, "run": {"seed": seed}})
    spec = cfg.action_spec()
    venv = VecNormalize(DummyVecEnv([lambda: ActionModeWrapper(
        gym.make("SpaceManipulator-v0", task="random", duration=duration), spec)]), norm_obs=True, norm_reward=False)
    rng = np.random.default_rng(seed)
    venv.obs_rms.mean = rng.normal(0.0, 0.3, spec.observation_size)
    venv.obs_rms.var = rng.uniform(0.5, 2.0, spec.observation_size)
    model = PPO("MlpPolicy", venv, policy_kwargs={"net_arch": [16, 16]}, n_steps=16, batch_size=16, seed=seed,
                verbose=0)
    with torch.no_grad():
        if constant is None:
            model.policy.action_net.weight.mul_(3.0)  # null speeds of ~0.01 rad/s that vary with the state
        else:
            model.policy.action_net.weight.zero_()
            model.policy.action_net.bias.fill_(constant)
    return model, cfg


def _mujoco_episodes(policy, duration: float, seeds: list[int]) -> tuple[list[dict], np.ndarray]:
    """Final infos and the null speeds [len(seeds)×T] the loaded model's decoder commanded."""
    env = gym.make("SpaceManipulator-v0", task="random", duration=duration)
    infos, speeds = [], []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        policy.reset(env)
        row = []
        while True:
            action, _ = policy.predict(obs)
            row.append(policy.decoder.speed)
            obs, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                break
        infos.append(info)
        speeds.append(row)
    return infos, np.array(speeds)


@pytest.mark.parametrize("constant", [None, 0.3], ids=["random-actor", "constant-actor"])
def test_twin_rollout_is_the_mujoco_episode_of_the_saved_model(constant, tmp_path):
    """5 s episodes (the twin's torque error grows as the motion gets faster: 0.3 % seen at 1 s, 0.05 % at 5 s)."""
    duration = 5.0
    model, cfg = _model(duration, constant)
    save_agent(model, str(tmp_path), cfg)
    loaded = LearnedPolicy(str(tmp_path))
    assert loaded.spec == cfg.action_spec() and loaded.spec.observation_size == 39
    infos, mujoco_speeds = _mujoco_episodes(loaded, duration, SEEDS)
    twin = Twin(EnvSettings(duration=duration))
    out = policy_rollout(model.policy, cfg.action_spec(), normalizer_of(model), twin, twin.tasks_from_seeds(SEEDS))
    assert out.speeds.shape == (len(SEEDS), 50) and out.success.all()
    # the same null speeds (the actor's mean, through the same observations and normalization) …
    np.testing.assert_allclose(out.speeds, mujoco_speeds, rtol=0, atol=1e-5)
    if constant is not None:
        np.testing.assert_allclose(out.speeds, np.float32(constant), rtol=0, atol=1e-7)
    else:
        assert np.ptp(mujoco_speeds) > 5e-3  # a state-dependent actor
    # … and the same episode torque, to the twin's accuracy
    np.testing.assert_allclose(out.torque, [i["episode_torque"] for i in infos], rtol=1e-3)
    assert all(i["success"] for i in infos)


def test_the_loaders_tensor_normalizer_is_vec_normalizes(tmp_path):
    model, cfg = _model(1.0)
    save_agent(model, str(tmp_path), cfg)
    loaded = LearnedPolicy(str(tmp_path))
    obs = np.random.default_rng(1).normal(0.0, 3.0, (5, 39)).astype(np.float32)
    expected = np.array([loaded.normalize(o) for o in obs])
    for normalizer in (loaded.twin_normalizer(), normalizer_of(model)):
        np.testing.assert_allclose(normalizer(obs), expected, rtol=0, atol=1e-6)
    clipped = ObservationNormalizer.from_stats(np.zeros(2), np.ones(2), 0.0, 2.0)(np.array([[5.0, -0.5]]))
    assert clipped.tolist() == [[2.0, -0.5]]
    identity = ObservationNormalizer.from_vec_normalize(None, 3)
    np.testing.assert_array_equal(identity(np.array([[1.0, -200.0, 3.0]])), [[1.0, -200.0, 3.0]])


def test_twin_rollouts_refuse_what_the_twin_cannot_run(tmp_path):
    model, cfg = _model(1.0)
    twin = Twin(EnvSettings(duration=1.0))
    tasks = twin.tasks_from_seeds(SEEDS)
    for spec, match in ((dataclasses.replace(cfg.action_spec(), residual=True), "non-residual"),
                        (dataclasses.replace(cfg.action_spec(), action_mode="null_knots"), "one env step")):
        with pytest.raises(ValueError, match=match):
            policy_rollout(model.policy, spec, normalizer_of(model), twin, tasks)
    assert actor_mean(model.policy, torch.zeros(3, 39)).shape == (3, 1)
