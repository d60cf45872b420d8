"""``mpc``: the first plan over batched candidates, re-plans from the measured state on corrections over
the steps left, K = 0 replaying the warm start, no decision raising the twin's objective, and its options."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from envs.seeds import VALIDATION_SEEDS
from envs.twin import Twin
from evaluate.rollout import run_episode
from policies import make_policy
from policies.mpc import MPC, MPCConfig
from policies.optimal import NullProfilePolicy, horizon_basis

SHORT = dict(duration=3.0)  # 30 agent steps: fast, and still several re-plans


def _env(**kwargs) -> gym.Env:
    return gym.make("SpaceManipulator-v0", task="random", **{**SHORT, **kwargs})


def test_k_0_replays_the_warm_start():
    """With K = 0 every re-plan keeps the plan as it is: the MuJoCo episode is the first plan's replay."""
    env = _env()
    mpc = MPC(iterations=0, network="")
    obs, _ = env.reset(seed=VALIDATION_SEEDS[7])
    mpc.reset(env)
    first = mpc.speeds.copy()
    info = run_episode(mpc, env, seed=VALIDATION_SEEDS[7]).info
    np.testing.assert_array_equal(mpc.speeds, first)
    replay = run_episode(NullProfilePolicy(first), env, seed=VALIDATION_SEEDS[7]).info
    assert info["episode_torque"] == replay["episode_torque"] and info["success"]
    assert len(mpc.decision_seconds) == 2 + env.unwrapped.n_steps - 1  # two first plans, then one per step


def test_no_decision_raises_the_twins_objective_over_its_start(monkeypatch):
    """At every re-plan the twin scores the corrected plan from the env's state no higher than the plan it
    started from (x = 0), and the corrections do change the plan."""
    env = _env()
    mpc = MPC(iterations=5, network="")
    records = []
    original = MPC.replan

    def checked(self) -> None:
        before = self.speeds.copy()
        original(self)
        twin = self._planner
        state, task = twin.state_from_env(self._bound_env())
        basis = horizon_basis(self.config.n_coef, twin.settings, int(state["step"][0]))
        zero = np.zeros((1, basis.shape[1]))
        f_before, _, _ = twin.objective(task, basis, zero, self._solver.weights, state, False, before)
        f_after, _, _ = twin.objective(task, basis, zero, self._solver.weights, state, False, self.speeds)
        records.append((f_before[0], f_after[0], np.abs(self.speeds - before).max()))

    monkeypatch.setattr(MPC, "replan", checked)
    for seed in VALIDATION_SEEDS[20:22]:
        info = run_episode(mpc, env, seed=seed).info
        assert info["success"]
    before, after, change = np.array(records).T
    assert len(records) == 2 * (env.unwrapped.n_steps - 1)
    assert (after <= before).all()
    assert (change > 1e-6).sum() > len(records) // 2  # the re-plans do correct the plan


def test_the_first_plan_takes_the_networks_candidate_and_the_solvers_starts():
    """The shipped network's plan is one of the first plan's starts, with zero, rns and the random ones, in one
    batched solve; every = 0 plans once, on the full 10 s task."""
    env = gym.make("SpaceManipulator-v0", task="random")
    once = make_policy("mpc:every=0")
    assert isinstance(once, MPC) and once.config.every == 0 and once.agent is not None
    assert once._solver is None  # the twins are built at the first reset
    info = run_episode(once, env, seed=VALIDATION_SEEDS[40]).info
    assert info["success"] and len(once.decision_seconds) == 1
    assert once.first_kind in ("network", "zero", "rns", "random")
    assert once._solver.config.restarts == MPCConfig().first_restarts + 1  # the network's start on top
    kinds = once._solver.starts(Twin().tasks_from_seeds([VALIDATION_SEEDS[40]]), initial=np.zeros((1, 12)))[1]
    assert kinds[:3] == ["zero", "rns", "initial"] and set(kinds[3:]) == {"random"}


def test_options_are_parsed_and_bad_ones_refused_with_one_line():
    cfg = MPCConfig.parse("iterations=3, every=2,budget_ms=1.5,n_coef=6,control_dt=0.005,network=")
    assert (cfg.iterations, cfg.every, cfg.budget_ms, cfg.n_coef, cfg.network) == (3, 2, 1.5, 6, "")
    for text, match in (("iterations=-1", "iterations must be a non-negative integer"),
                        ("iterations=x", "iterations must be int"), ("budget_ms=-2", "budget_ms must be"),
                        ("n_coef=3", "n_coef must be at least 4"), ("horizon=5", "key=value pairs of"),
                        ("every", "key=value pairs of"), ("control_dt=0", "control_dt must be positive"),
                        ("first_restarts=1", "first_restarts must be at least 2")):
        with pytest.raises(ValueError, match=match):
            make_policy(f"mpc:{text}")
    with pytest.raises(FileNotFoundError):
        make_policy("mpc:network=/nonexistent/model")


def test_a_budget_sets_how_many_evaluations_each_decision_makes():
    """budget_ms instead of K: each re-plan iterates until its wall-time budget, so ten times the budget
    buys more evaluations (no wall time asserted: that is the benchmark's job)."""
    counts = {}
    for budget in (2.0, 20.0):
        env = _env()
        mpc = MPC(budget_ms=budget, network="", iterations=0)
        info = run_episode(mpc, env, seed=VALIDATION_SEEDS[30]).info
        assert info["success"] and len(mpc.evaluations) == len(mpc.decision_seconds) - 1
        counts[budget] = np.median(mpc.evaluations)
    assert counts[20.0] > counts[2.0]


def test_budget_curve_command_writes_its_table_and_figure(tmp_path, capsys):
    from evaluate.mpc_budget import main

    assert main(["--budgets", "2", "--seeds", "1000", "--workers", "1", "--out", str(tmp_path), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "| 2 |" in out and all((tmp_path / name).is_file() for name in ("budget.json", "budget.csv", "budget.png"))
    for argv, message in ((["--budgets", "0"], "--budgets must be positive"), (["--seeds", "x"], "bad seed list"),
                          (["--workers", "0"], "--workers must be at least 1")):
        assert main([*argv, "--out", str(tmp_path / "no")]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "no").exists()


def test_correct_plans_never_raises_a_rows_objective():
    """The batched correction (``mpc``'s re-plan and DAgger's mpc expert): per row, the twin's objective of
    the returned plan is at most the given plan's, from a mid-episode state."""
    from policies.mpc import correct_plans
    from policies.optimal import ProfileSolver

    twin = Twin.from_env(_env().unwrapped)
    tasks = twin.tasks_from_seeds([VALIDATION_SEEDS[i] for i in (2, 5, 9)])
    states = twin.reset(tasks)
    twin.step(states, tasks, np.zeros((3, 3)))  # one agent step in
    solver = ProfileSolver(twin)
    plans = np.random.default_rng(0).normal(0.0, 0.1, (3, twin.n_steps))
    basis = horizon_basis(6, twin.settings, 1)
    new, evaluations = correct_plans(twin, tasks, states, plans, basis, solver.weights, 8, 8, 1.0)
    zero = np.zeros((3, basis.shape[1]))
    before = twin.objective(tasks, basis, zero, solver.weights, states, gradient=False, offsets=plans)[0]
    after = twin.objective(tasks, basis, zero, solver.weights, states, gradient=False, offsets=new)[0]
    assert evaluations == 8 and (after <= before).all() and (after < before).any()
    np.testing.assert_array_equal(new[:, :1], plans[:, :1])  # the past is not re-planned
