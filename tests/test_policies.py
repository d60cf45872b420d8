"""Analytic policies: pinv, the DME expert (and its gradient variant), and the off-line optimum."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest

from policies import (
    DMEExpert,
    DMEGradient,
    DMEHold,
    OptimalControl,
    PseudoInverse,
    make_policy,
)
from policies.base import rollout
from policies.optimal import load_cache, task_key

CACHED_SEEDS = [1000, 1001, 1002, 1003, 1004]


def _run(policy, task="reference", seed=None):
    env = gym.make("SpaceManipulator-v0", task=task)
    obs, _ = env.reset(seed=seed)
    policy.reset(env)
    deviations = []
    while True:
        action, state = policy.predict(obs)
        assert state is None and action.shape == (3,) and action.dtype == np.float32
        assert np.all(np.abs(action) <= 1.0)
        obs, _, terminated, truncated, info = env.step(action)
        deviations.append(info["dme_deviation"])
        if terminated or truncated:
            env.close()
            return info, np.array(deviations)


def test_pinv_is_zero_action():
    """PseudoInverse acts 0 everywhere, so its episode is the zero-action episode, bit for bit."""
    info, _ = _run(PseudoInverse())
    assert info["success"]
    env = gym.make("SpaceManipulator-v0")
    env.reset()
    while True:
        *_, terminated, truncated, zero = env.step(np.zeros(3))
        if terminated or truncated:
            break
    assert zero["episode_torque"] == info["episode_torque"]
    assert PseudoInverse().predict(np.ones(31, dtype=np.float32))[0].tolist() == [0.0, 0.0, 0.0]


def test_dme_expert_turns_the_major_axis_toward_the_motion():
    """Paper Fig. 9: the deviation angle decreases over the reference motion, and more
    than it does under the pseudo-inverse (at an alignment gain strong enough to show it;
    the shipped default, chosen for torque, is much weaker)."""
    _, pinv_dev = _run(PseudoInverse())
    _, dme_dev = _run(DMEExpert(gain=0.2, h_damping=0.05))
    assert dme_dev[-1] < dme_dev[0] - np.radians(10)
    assert dme_dev[-1] < pinv_dev[-1] - np.radians(5)


@pytest.mark.parametrize("policy_spec", ["pinv", "dme", "dme-hold", "dme-gradient", "rns"])
def test_analytic_policies_succeed_on_reference_and_random_tasks(policy_spec):
    for task, seed in [("reference", None)] + [("random", s) for s in range(100, 105)]:
        info, _ = _run(make_policy(policy_spec), task, seed)
        assert info["success"], (policy_spec, task, seed)


def test_cached_optimal_policy_succeeds_and_beats_pinv():
    cache = load_cache(OptimalControl().cache_path)
    policy = OptimalControl(solve_missing=False)
    for task, seed in [("reference", None)] + [("random", s) for s in CACHED_SEEDS]:
        env = gym.make("SpaceManipulator-v0", task=task)
        env.reset(seed=seed)
        assert task_key(env) in cache, "run `python -m policies.solve_optimal` to fill the cache"
        info, _ = _run(policy, task, seed)
        pinv, _ = _run(PseudoInverse(), task, seed)
        assert info["success"], (task, seed)
        assert info["episode_torque"] < pinv["episode_torque"], (task, seed)


def test_optimal_control_solves_a_missing_task_once_and_caches_it(tmp_path):
    """An uncached task is solved on the twin (a 1 s episode), measured in MuJoCo, stored in the user
    cache (never in the cache it reads first, e.g. the shipped one), and then read back: the caller's
    env keeps its episode."""
    from envs.seeds import TRAINING_SEED_START
    from policies.optimal import SolverConfig

    shipped, cache = tmp_path / "shipped.json", tmp_path / "user" / "cache.json"
    shipped.write_text("{}\n")
    config = SolverConfig(n_coef=4, restarts=3, coarse_evals=5, fine_evals=1)
    policy = OptimalControl(cache_path=str(shipped), user_cache=str(cache), config=config)
    env = gym.make("SpaceManipulator-v0", task="random", duration=1.0)
    obs, _ = env.reset(seed=TRAINING_SEED_START + 3)
    env.step(np.zeros(3))
    policy.reset(env)
    assert env.unwrapped.step_count == 1  # solved on a private copy
    entry = load_cache(str(cache))[task_key(env)]
    assert entry["success"] and entry["n_coef"] == 4 and entry["coefficients"] == policy.last_result.coefficients
    info = rollout(env, policy, {"q0": env.unwrapped.task.q0.copy(), "target": env.unwrapped.task.target.copy()})
    assert info["episode_torque"] == entry["episode_torque"]  # the policy replays what was measured
    stamp = cache.stat().st_mtime_ns
    OptimalControl(cache_path=str(shipped), user_cache=str(cache), solve_missing=False).reset(env)  # now cached
    assert cache.stat().st_mtime_ns == stamp and shipped.read_text() == "{}\n"


def test_optimal_without_cache_entry_refuses_when_told_not_to_solve(tmp_path):
    env = gym.make("SpaceManipulator-v0")
    env.reset()
    with pytest.raises(KeyError, match="not in the optimal-control cache"):
        OptimalControl(cache_path=str(tmp_path / "empty.json"), user_cache=str(tmp_path / "user.json"),
                       solve_missing=False).reset(env)


def test_policies_record_clipping_and_pickle():
    policy = DMEExpert(gain=5.0, h_damping=0.01)  # aggressive, so actions saturate
    info, _ = _run(policy)
    assert policy.action_count == 100 and policy.clip_count > 0
    clone = pickle.loads(pickle.dumps(policy))
    assert clone.env is None and clone.gain == 5.0
    info2, _ = _run(clone)
    assert info2["episode_torque"] == pytest.approx(info["episode_torque"], rel=1e-12)


def test_bad_policy_arguments():
    with pytest.raises(ValueError, match="gain"):
        DMEExpert(gain=0.0)
    with pytest.raises(ValueError, match="gain"):
        DMEGradient(gain=float("nan"))
    with pytest.raises(ValueError, match="h_damping"):
        DMEHold(h_damping=-0.1)
    with pytest.raises(ValueError, match="unknown policy"):
        make_policy("dmee")
    with pytest.raises(RuntimeError, match="reset"):
        DMEExpert().predict(np.zeros(31, dtype=np.float32))
    with pytest.raises(FileNotFoundError):
        make_policy("ppo:/nonexistent/model")


def test_reaction_null_space_keeps_the_base_still_and_saves_torque():
    pinv, _ = _run(PseudoInverse())
    from policies import ReactionNullSpace

    rns, _ = _run(ReactionNullSpace())
    assert abs(rns["base_attitude_change"]) < 0.25 * abs(pinv["base_attitude_change"])
    assert rns["episode_torque"] < 0.8 * pinv["episode_torque"]
