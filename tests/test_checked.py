"""``ppo-checked`` and the compiled actor rollout it stands on: the compiled network matches the torch
actor on the twin, the check picks the candidate the twin scores lowest, and the episode is then the
chosen policy's own."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from envs.seeds import VALIDATION_SEEDS
from envs.settings import EnvSettings
from envs.twin import Twin
from evaluate.rollout import run_episode
from policies import make_policy
from policies.action_modes import ActionSpec
from policies.checked import CANDIDATES, CheckedNetwork
from policies.learned import LearnedPolicy
from policies.twin_rollout import CompiledActor, ObservationNormalizer, policy_rollout

SEEDS = [VALIDATION_SEEDS[i] for i in (3, 11, 27, 40)]


@pytest.fixture(scope="module")
def shipped() -> LearnedPolicy:
    return LearnedPolicy()


def test_the_compiled_rollout_matches_the_torch_actor_on_the_twin(shipped):
    """One compiled call per batch against the Python loop of torch calls (float32 there, float64 here)."""
    twin = Twin(EnvSettings.from_kwargs({"task": "random", "duration": 3.0}))
    tasks = twin.tasks_from_seeds(SEEDS)
    args = (shipped.model.policy, shipped.spec, shipped.twin_normalizer(), twin, tasks)
    torch_loop = policy_rollout(*args, keep_observations=True)  # keeping observations takes the Python loop
    compiled = policy_rollout(*args)
    np.testing.assert_allclose(compiled.torque, torch_loop.torque, rtol=1e-5)
    np.testing.assert_allclose(compiled.speeds, torch_loop.speeds, atol=1e-5)
    assert compiled.success.tolist() == torch_loop.success.tolist()


def test_a_sac_actor_with_relu_compiles_and_matches(tmp_path):
    """A SAC actor (ReLU layers, tanh-squashed mean) on the twin: the same actions as torch's."""
    from stable_baselines3 import SAC

    from train.twin_vec_env import TwinVecEnv

    spec = ActionSpec(action_mode="null_speed", task_features=True, drop_observations=(8, 9, 10))
    venv = TwinVecEnv(2, spec, task="random", duration=2.0)
    torch.manual_seed(0)
    model = SAC("MlpPolicy", venv, policy_kwargs={"net_arch": [32, 16]}, seed=0, device="cpu")
    venv.close()
    twin = Twin(EnvSettings.from_kwargs({"task": "random", "duration": 2.0}))
    tasks = twin.tasks_from_seeds(SEEDS[:2])
    size = spec.observation_size
    normalizer = ObservationNormalizer.from_stats(np.full(size, 0.1), np.full(size, 2.0), 1e-8, 5.0)
    assert CompiledActor.unsupported(model.policy, spec) is None
    torch_loop = policy_rollout(model.policy, spec, normalizer, twin, tasks, keep_observations=True)
    compiled = policy_rollout(model.policy, spec, normalizer, twin, tasks)
    np.testing.assert_allclose(compiled.speeds, torch_loop.speeds, atol=1e-5)
    np.testing.assert_allclose(compiled.torque, torch_loop.torque, rtol=1e-5)


def test_what_the_compiled_rollout_refuses(shipped):
    assert "null_speed" in CompiledActor.unsupported(shipped.model.policy, ActionSpec(action_mode="null_accel"))
    with pytest.raises(ValueError, match="null_speed"):
        CompiledActor.from_policy(shipped.model.policy, ActionSpec(action_mode="joint"),
                                  shipped.twin_normalizer())


@pytest.mark.parametrize("seed", SEEDS)
def test_the_check_never_picks_a_candidate_the_twin_scores_worse(seed, shipped):
    """The candidates' twin torques, recomputed independently (the torch loop, the zero profile, the rns
    law's profile), and the choice is their minimum; the MuJoCo episode is the chosen policy's own."""
    env = gym.make("SpaceManipulator-v0", task="random")
    checked = CheckedNetwork(heads="")  # the network, pinv and rns only (tests/test_plan_heads.py: with heads)
    env.reset(seed=seed)
    checked.reset(env)
    twin = Twin.from_env(env.unwrapped)
    state, task = twin.state_from_env(env.unwrapped)
    network = policy_rollout(shipped.model.policy, shipped.spec, shipped.twin_normalizer(), twin, task,
                             state.copy(), keep_observations=True)
    rns = make_policy("rns")
    pinv = twin.rollout(task, np.zeros(twin.n_steps), state.copy())
    rns_out = twin.rollout(task, rns.twin_speeds(twin, task, state),
                           state.copy())
    expected = {"network": network, "pinv": pinv, "rns": rns_out}
    for name in CANDIDATES:
        out = expected[name]
        if out.success[0]:
            assert checked.twin_torque[name] == pytest.approx(float(out.torque[0]), rel=1e-5)
        else:
            assert checked.twin_torque[name] == np.inf
    assert checked.twin_torque[checked.choice] == min(checked.twin_torque.values())
    info = run_episode(checked, env, seed=seed).info
    alone = make_policy("ppo") if checked.choice == "network" else make_policy(checked.choice)
    assert info["episode_torque"] == run_episode(alone, env, seed=seed).info["episode_torque"]
    assert len(checked.decision_seconds) == 2  # one check per episode


def test_checked_needs_a_model_the_twin_can_run(tmp_path):
    with pytest.raises(FileNotFoundError):
        make_policy(f"ppo-checked:{tmp_path / 'nothing'}")
    with pytest.raises(ValueError, match="takes no options"):
        make_policy("rns:x")
