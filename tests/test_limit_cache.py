"""The shipped limit cache (policies/pretrained/limit_cache.json): its headline claims, and the ``limit`` policy
replaying it in MuJoCo; the build command's refusals, and on Ray."""

from __future__ import annotations

import json
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401
from envs.seeds import SCOREBOARD_SEEDS
from policies.limit import cache as limit_cache

PROBLEMS = limit_cache.read(limit_cache.DEFAULT_CACHE)


def _entries(name: str) -> list[dict]:
    return list(PROBLEMS.get(name, {}).get("tasks", {}).values())


def test_the_shipped_cache_covers_the_scoreboard():
    """The tube and exact problems hold the reference task and every scoreboard seed."""
    for name in ("tube", "exact"):
        seeds = {e["seed"] for e in _entries(name)}
        assert seeds >= {None, *SCOREBOARD_SEEDS}, name


@pytest.mark.parametrize("name", limit_cache.shipped_problems())
def test_every_replay_succeeds_within_one_percent_of_its_objective(name):
    """MuJoCo's open-loop replay of every stored solution meets the env's success rules, and its torque is the
    OCP's objective to 1 %; a torque-limited problem's replay never passes its limit."""
    entries = _entries(name)
    assert entries, f"the shipped cache holds no {name!r} problem"
    bound = limit_cache.problem_config(name).torque_limit
    for e in entries:
        assert e["replay"]["success"], (name, e["seed"])
        assert abs(e["episode_torque"] / e["objective"] - 1) < 0.01, (name, e["seed"])
        assert e["replay"]["peak_torque"] <= bound * (1 + 1e-6), (name, e["seed"])


def test_the_exact_tracking_limit_never_exceeds_the_cache():
    """On every task the shipped caches share, exact tracking costs no more than the cache's null-speed optimum
    (both MuJoCo's episode torque): any torque sequence is allowed, the action space's profiles included."""
    entries = _entries("exact")
    assert entries
    over = [(e["seed"], e["episode_torque"] / e["optimal_torque"]) for e in entries
            if e["episode_torque"] > e["optimal_torque"]]
    assert not over


@pytest.mark.parametrize("seed", [None, 1000, 1057])
def test_the_limit_policy_replays_the_cache_in_mujoco(seed):
    """``limit`` through the env's torque mode reproduces the stored replay: its torque, errors and success."""
    from evaluate.rollout import make_env, run_episode
    from policies import make_policy
    from policies.optimal.cache import task_key

    policy = make_policy("limit")
    env = make_env("reference" if seed is None else "random", policy)
    result = run_episode(policy, env, seed=seed)
    entry = limit_cache.lookup("tube", task_key(env, "nominal"), (limit_cache.DEFAULT_CACHE,))
    assert result.info["episode_torque"] == pytest.approx(entry["episode_torque"], rel=1e-9)
    assert result.info["max_hand_error"] == pytest.approx(entry["replay"]["max_error"], rel=1e-6)
    assert result.info["success"] and result.info["max_hand_error"] < 0.05


def test_the_limit_at_a_torque_limit_is_that_problems():
    """In an env with ``torque_limit`` L the default problem is ``tube@L``, whose replay never passes L."""
    from policies.limit.policy import LimitPolicy

    for limit in limit_cache.TORQUE_LIMITS:
        env = gym.make("envs:SpaceManipulator-v0", action_mode="torque", torque_limit=limit)
        assert LimitPolicy().problem_for(env) == f"tube@{limit:g}"
    env = gym.make("envs:SpaceManipulator-v0", action_mode="torque", torque_limit=(50.0, 30.0, 20.0))
    assert LimitPolicy().problem_for(env) == "tube"


@pytest.mark.parametrize("name, match", [("tubes", "unknown"), ("tube@-5", "positive"), ("tube@x", "N·m"),
                                         ("exact@inf", "finite")])
def test_bad_problems_are_refused(name, match):
    with pytest.raises(ValueError, match=match):
        limit_cache.problem_config(name)


def _build(argv, capsys):
    from policies.limit.build import main

    rc = main(argv)
    out = capsys.readouterr()
    return rc, out.out, out.err


@pytest.mark.parametrize("argv, match", [(["--problems", "tube@0"], "positive"), (["--workers", "0"], "--workers"),
                                         (["--seeds", "x"], "seed"), (["--seeds", "", "--no-reference"], "no task")])
def test_the_build_refuses_bad_input_in_one_line(argv, match, capsys, tmp_path):
    rc, _, err = _build([*argv, "--cache", str(tmp_path / "c.json")], capsys)
    assert rc == 2 and match in err and len(err.strip().splitlines()) == 1


def test_the_build_refuses_a_corrupt_cache_and_keeps_it(capsys, tmp_path):
    path = tmp_path / "c.json"
    path.write_text("{bad json")
    rc, _, err = _build(["--report", "--cache", str(path)], capsys)
    assert rc == 2 and "does not parse" in err and len(err.strip().splitlines()) == 1
    assert path.read_text() == "{bad json"


def test_ray_rebuilds_the_shipped_entry(capsys, tmp_path, tmp_path_factory):
    """One exact-tracking task (seed 1000) built on a local 2-CPU Ray cluster is the shipped cache's entry
    (IPOPT is deterministic: the same torques to round-off across machines); a rerun skips it."""
    pytest.importorskip("casadi")
    ray = pytest.importorskip("ray")
    path = str(tmp_path / "ray.json")
    args = ["--problems", "exact", "--seeds", "1000", "--no-reference", "--cache", path]
    ray.init(num_cpus=2, include_dashboard=False, object_store_memory=80 * 2**20, log_to_driver=False,
             _temp_dir=str(tmp_path_factory.mktemp("ray")))
    try:
        rc, out, _ = _build([*args, "--ray-address", ray.get_runtime_context().gcs_address], capsys)
        assert rc == 0 and "1 jobs" in out
    finally:
        ray.shutdown()
    built = json.load(open(path))["problems"]["exact"]["tasks"]
    shipped = {k: v for k, v in PROBLEMS["exact"]["tasks"].items() if v["seed"] == 1000}
    assert built.keys() == shipped.keys()
    for key in built:
        np.testing.assert_allclose(built[key]["torques"], shipped[key]["torques"], rtol=0, atol=1e-4)
        assert built[key]["episode_torque"] == pytest.approx(shipped[key]["episode_torque"], rel=1e-6)
    rc, out, _ = _build(args, capsys)
    assert rc == 0 and "0 jobs" in out


def test_the_scoreboard_gives_every_policy_its_ratio_to_the_limit():
    """``limit_task_ratio``: the median over tasks both solve of τ / τ_limit (a failed task left out), beside the
    ratio to pinv; the peak torque's median over the episodes that ran."""
    from evaluate.scoreboard import aggregate

    def row(policy, seed, torque, success=True, peak=10.0):
        return {"policy": policy, "task": "random", "seed": seed, "status": "ok", "success": success,
                "episode_torque": torque, "episode_torque_l2": torque, "final_hand_error": 1e-3,
                "max_hand_error": 1e-3, "base_attitude_change_deg": 1.0, "mean_dme_deviation_deg": 1.0,
                "episode_peak_torque": peak}

    rows = [row("pinv", 1, 100.0), row("pinv", 2, 200.0), row("pinv", 3, 300.0),
            row("limit", 1, 20.0), row("limit", 2, 50.0), row("limit", 3, 60.0, peak=300.0),
            row("mpc", 1, 40.0), row("mpc", 2, 100.0), row("mpc", 3, 90.0, success=False)]
    agg = aggregate(rows)["random"]
    assert agg["mpc"]["limit_task_ratio"] == 2.0 and agg["mpc"]["limit_paired_tasks"] == 2
    assert agg["limit"]["limit_task_ratio"] == 1.0
    assert agg["pinv"]["limit_task_ratio"] == 5.0  # tasks 1, 2, 3: 5, 4, 5
    assert agg["limit"]["peak_torque_median"] == 10.0


def test_replaying_the_limit_needs_no_casadi():
    """The core install has no CasADi: the ``limit`` policy replays the shipped cache without importing it."""
    code = ("import sys; sys.modules['casadi'] = None\n"
            "from evaluate.rollout import make_env, run_episode\nfrom policies import make_policy\n"
            "p = make_policy('limit'); r = run_episode(p, make_env('reference', p))\n"
            "assert r.info['success'] and 'casadi' not in [m for m in sys.modules if sys.modules[m]]\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
