"""Plan heads: the winner-takes-all fit, the NumPy forward against torch's, the file round trip, the
command's refusals, and ``ppo-checked`` with heads choosing the lowest exact twin torque."""

from __future__ import annotations

import json
import os

import gymnasium as gym
import numpy as np
import pytest

from envs.seeds import VALIDATION_SEEDS
from evaluate.rollout import run_episode
from policies import profile_set
from policies.checked import CheckedNetwork
from policies.optimal import NullProfilePolicy
from policies.plan_heads import PlanHeads
from train.plan_heads import best_of_heads, fit, main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def heads_file(tmp_path_factory) -> str:
    """Heads fitted to 64 training optima for a few epochs (enough to exercise every path)."""
    data = profile_set.load(os.path.join(ROOT, "train/data/optimal_profiles")).select(slice(0, 64))
    heads = fit(data.seed, data.coefficients, heads=4, epochs=3, hidden=32, log=None)
    path = str(tmp_path_factory.mktemp("heads") / "heads.npz")
    heads.save(path)
    return path


def test_one_head_fits_the_optima_of_a_single_branch_exactly():
    """With one head and one task, the fit is a regression to that task's optimum."""
    data = profile_set.load(os.path.join(ROOT, "train/data/optimal_profiles")).select(slice(0, 1))
    heads = fit(np.repeat(data.seed, 8), np.repeat(data.coefficients, 8, 0), heads=1, epochs=200, hidden=16,
                learning_rate=1e-2, log=None)
    from envs.settings import EnvSettings
    from envs.twin import Twin

    task = Twin(EnvSettings.from_kwargs({"task": "random"})).tasks_from_seeds([int(data.seed[0])])
    plan = heads.coefficients(task["q_start"], task["delta"])
    assert plan.shape == (1, 1, 12)
    np.testing.assert_allclose(plan[0, 0], data.coefficients[0], atol=1e-3)


def test_the_file_round_trip_and_shapes(heads_file, tmp_path):
    heads = PlanHeads.load(heads_file)
    plans = heads.coefficients(np.zeros((5, 3)) + 0.3, np.ones((5, 2)) * 0.5)
    assert heads.heads == 4 and heads.n_coef == 12 and plans.shape == (5, 4, 12) and np.isfinite(plans).all()
    with pytest.raises(FileNotFoundError):
        PlanHeads.load(str(tmp_path / "none.npz"))
    np.savez(tmp_path / "bad.npz", x=1)
    with pytest.raises(ValueError, match="not a set of plan heads"):
        PlanHeads.load(str(tmp_path / "bad.npz"))


def test_best_of_heads_is_the_minimum_over_the_heads_twin_rollouts(heads_file):
    heads = PlanHeads.load(heads_file)
    seeds = np.array(list(VALIDATION_SEEDS[:3]))
    best, which = best_of_heads(heads, seeds)
    from envs.settings import EnvSettings
    from envs.twin import Twin
    from policies.optimal import agent_step_basis

    twin = Twin(EnvSettings.from_kwargs({"task": "random"}))
    tasks = twin.tasks_from_seeds(seeds.tolist())
    plans = heads.coefficients(tasks["q_start"], tasks["delta"]) @ agent_step_basis(12, twin.settings).T
    for i in range(3):
        out = twin.rollout(tasks[i:i + 1].repeat(4), plans[i])
        torque = np.where(out.success, out.torque, np.inf)
        assert best[i] == torque.min() and which[i] == torque.argmin()


def test_the_command_writes_heads_and_a_report_and_refuses_bad_input(tmp_path, capsys):
    small = tmp_path / "train"
    profile_set.write_part(str(small), profile_set.load(os.path.join(ROOT, "train/data/optimal_profiles")).select(
        slice(0, 32)))
    validation = tmp_path / "validation"
    profile_set.write_part(str(validation), profile_set.load(
        os.path.join(ROOT, "train/data/validation_profiles")).select(slice(0, 4)))
    out = str(tmp_path / "h.npz")
    assert main(["--dataset", str(small), "--validation-dataset", str(validation), "--heads", "2", "--epochs", "2",
                 "--out", out]) == 0
    report = json.load(open(tmp_path / "h.json"))
    assert report["tasks"] == 32 and report["validation_tasks"] == 4 and PlanHeads.load(out).heads == 2
    assert main(["--dataset", str(validation), "--validation-dataset", str(validation), "--out", out]) == 2
    assert "training seeds" in capsys.readouterr().err
    assert main(["--heads", "0"]) == 2
    assert main(["--out", str(tmp_path / "h.zip")]) == 2


@pytest.mark.parametrize("seed", [VALIDATION_SEEDS[i] for i in (4, 19)])
def test_checked_with_heads_scores_the_best_ranked_plans_exactly_and_picks_the_lowest(seed, heads_file):
    """The plans (pinv's, rns's, the heads') ranked on the 50 ms twin, the best two scored exactly beside
    the network, the lowest chosen; a chosen head's plan is replayed as the optimum is."""
    from envs.twin import Twin
    from policies import make_policy
    from policies.optimal import agent_step_basis

    env = gym.make("SpaceManipulator-v0", task="random")
    checked = CheckedNetwork(heads=heads_file, exact_heads=2)
    env.reset(seed=seed)
    checked.reset(env)
    twin = Twin.from_env(env.unwrapped)
    state, task = twin.state_from_env(env.unwrapped)
    rns = make_policy("rns")
    heads = PlanHeads.load(heads_file)
    profiles = np.vstack([np.zeros(twin.n_steps),
                          rns.twin_speeds(twin, task, state)[0],
                          heads.coefficients(task["q_start"], task["delta"])[0] @ agent_step_basis(12, twin.settings).T])
    coarse = twin.with_tick(0.05).rollout(np.repeat(task, len(profiles)), profiles, np.repeat(state, len(profiles)))
    order = np.argsort(np.where(coarse.success, coarse.torque, np.inf), kind="stable")[:2]
    names = {["pinv", "rns"][i] if i < 2 else f"head{i - 2}" for i in order}
    scored = checked.twin_torque
    assert set(scored) == {"network"} | names
    assert scored[checked.choice] == min(scored.values())
    info = run_episode(checked, env, seed=seed).info
    if checked.choice.startswith("head"):
        replay = run_episode(NullProfilePolicy(checked._plans[checked.choice]), env, seed=seed).info
        assert info["episode_torque"] == replay["episode_torque"]
    assert info["success"]
