"""The evaluation CLI, its files, the rollout API and the figures."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import re
import statistics
import subprocess
import sys

import gymnasium as gym
import imageio.v3 as iio
import numpy as np
import pytest

from evaluate.__main__ import main
from evaluate.figures import FIGURE_FILES, ellipse_axes
from evaluate.rollout import PolicySpecError, load_policy, run_episode
from evaluate.scoreboard import PolicyEntry, aggregate, evaluate
from policies import make_policy

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SEEDS = [1000, 1001]
CLI_ARGS = ["--policy", "pinv", "--policy", "dme", "--task", "random", "--episodes", "2", "--quiet"]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _run_main(args: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(args)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    """One CLI run on a 2-task random set with figures: (out dir, stdout, results.json)."""
    out = tmp_path_factory.mktemp("eval")
    code, stdout, stderr = _run_main(CLI_ARGS + ["--out", str(out)])
    assert code == 0, stderr
    with open(out / "results.json") as f:
        report = json.load(f)
    return out, stdout, report


def _run_metadata(out) -> dict:
    with open(out / "run_metadata.json") as f:
        return json.load(f)


def _episode_row(report: dict, policy: str, seed: int) -> dict:
    rows = [r for r in report["episodes"] if r["policy"] == policy and r["seed"] == seed]
    assert len(rows) == 1
    return rows[0]


def test_cli_prints_the_table_and_writes_files(cli_run):
    out, stdout, report = cli_run
    assert "Random held-out tasks (2 tasks, seeds 1000–1001)" in stdout
    assert "Reference task" not in stdout  # --task random only
    assert "ratio of medians" in stdout and "median task ratio" in stdout
    table_lines = [line for line in stdout.splitlines() if line.startswith(("pinv ", "dme "))]
    assert len(table_lines) == 2
    assert "2/2" in table_lines[0]
    with open(out / "scoreboard.txt") as f:
        assert f.read().strip() in stdout
    assert {(r["policy"], r["seed"]) for r in report["episodes"]} == {(p, s) for p in ("pinv", "dme") for s in SEEDS}
    meta = report["metadata"]
    assert meta["seeds"] == {"random": SEEDS}
    assert meta["env"]["random"]["kwargs"] == {"task": "random"} and meta["env"]["random"]["timestep"] == 0.005
    run = _run_metadata(out)
    assert run["versions"]["mujoco"] and run["git_commit"] != "" and run["argv"][:2] == ["--policy", "pinv"]
    assert [p["spec"] for p in report["policies"]] == ["pinv", "dme"]
    with open(out / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4
    for row in rows:  # the CSV holds the JSON's numbers exactly
        ref = _episode_row(report, row["policy"], int(row["seed"]))
        assert float(row["episode_torque"]) == ref["episode_torque"]
        assert row["success"] == str(ref["success"])


@pytest.mark.parametrize("name", sorted(FIGURE_FILES.values()))
def test_figures_are_non_trivial_pngs(cli_run, name):
    out, _, report = cli_run
    path = out / name
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC
    assert len(data) > 15_000, f"{name} is only {len(data)} bytes"
    image = iio.imread(path)
    assert image.ndim == 3 and min(image.shape[:2]) > 200
    gray = image[..., :3].astype(float).mean(axis=2)
    assert gray.std() > 5.0  # not a blank canvas
    assert (gray < 100).mean() > 0.002  # something dark (lines, text) is drawn
    assert name in _run_metadata(out)["outputs"]["figures"].values()


def test_json_numbers_equal_a_direct_rollout(cli_run):
    _, _, report = cli_run
    env = gym.make("SpaceManipulator-v0", task="random")
    for spec in ("pinv", "dme"):
        for seed in SEEDS:
            result = run_episode(make_policy(spec), env, seed=seed)
            row = _episode_row(report, spec, seed)
            for key in ("episode_torque", "episode_torque_l2", "final_hand_error", "max_hand_error",
                        "base_attitude_change", "mean_dme_deviation"):
                assert row[key] == result.info[key], (spec, seed, key)
            assert row["success"] is bool(result.info["success"])
            assert row["q0_1"] == result.q0[0] and row["target_y"] == result.target[1]
            assert row["q_end_3"] == env.unwrapped.data.qpos[5] == result.q_final[2]  # the arm's final pose
    env.close()


def test_aggregates_follow_the_rows(cli_run):
    _, _, report = cli_run
    for policy in ("pinv", "dme"):
        agg = report["aggregates"]["random"][policy]
        torques = [r["episode_torque"] for r in report["episodes"] if r["policy"] == policy and r["success"]]
        assert agg["torque_median"] == pytest.approx(statistics.median(torques), rel=1e-12)
        assert agg["torque_mean"] == pytest.approx(statistics.fmean(torques), rel=1e-12)
    assert report["aggregates"]["random"]["pinv"]["ratio_of_medians"] == pytest.approx(1.0)
    ratios = [_episode_row(report, "dme", s)["episode_torque"] / _episode_row(report, "pinv", s)["episode_torque"]
              for s in SEEDS]
    assert report["aggregates"]["random"]["dme"]["median_task_ratio"] == pytest.approx(statistics.median(ratios))


def test_same_seeds_give_same_numbers_with_workers(cli_run, tmp_path):
    _, _, first = cli_run
    code, _, stderr = _run_main(CLI_ARGS + ["--out", str(tmp_path), "--no-figures", "--workers", "2"])
    assert code == 0, stderr
    with open(tmp_path / "results.json") as f:
        second = json.load(f)
    assert second["episodes"] == first["episodes"]
    assert second["aggregates"] == first["aggregates"]
    assert not any(name.endswith(".png") for name in os.listdir(tmp_path))


def test_aggregate_counts_torque_only_on_successes():
    def row(policy, seed, torque, success=True):
        return {"policy": policy, "task": "random", "seed": seed, "status": "ok", "success": success,
                "episode_torque": torque, "episode_torque_l2": torque / 2, "final_hand_error": 0.001,
                "max_hand_error": 0.002, "base_attitude_change_deg": -1.0, "mean_dme_deviation_deg": 30.0}

    rows = [row("pinv", 1, 10.0), row("pinv", 2, 20.0), row("pinv", 3, 30.0),
            row("x", 1, 5.0), row("x", 2, 1.0, success=False), row("x", 3, 24.0)]
    agg = aggregate(rows)["random"]
    assert agg["x"]["successes"] == 2 and agg["x"]["success_rate"] == pytest.approx(2 / 3)
    assert agg["x"]["torque_median"] == pytest.approx(14.5)  # the failed 1.0 does not count
    assert agg["x"]["ratio_of_medians"] == pytest.approx(14.5 / 20.0)
    assert agg["x"]["median_task_ratio"] == pytest.approx(statistics.median([0.5, 0.8]))
    assert agg["x"]["paired_tasks"] == 2
    assert agg["x"]["base_attitude_change_abs_mean_deg"] == pytest.approx(1.0)


@pytest.mark.parametrize("spec, message", [
    ("no-such-policy", "unknown policy 'no-such-policy'"),
    ("ppo:/definitely/missing/model", "model path not found"),
    ("pinv:extra", "takes no options"),
    ("optimal:/definitely/missing/cache.json", "optimal-control cache not found"),
])
def test_bad_policy_exits_2_with_one_line(spec, message, tmp_path):
    code, stdout, stderr = _run_main(["--policy", spec, "--out", str(tmp_path)])
    assert code == 2
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and lines[0].startswith("python -m evaluate: error:")
    assert "Traceback" not in stderr and stdout == ""
    assert not (tmp_path / "results.json").exists()


def test_corrupt_model_exits_2(tmp_path):
    (tmp_path / "model.zip").write_bytes(b"not a zip archive")
    code, _, stderr = _run_main(["--policy", f"ppo:{tmp_path}", "--out", str(tmp_path / "out")])
    assert code == 2 and "not a valid SB3 model archive" in stderr and "Traceback" not in stderr


def test_console_exit_status_is_2():
    env = {**os.environ, "PYTHONPATH": REPO + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.run([sys.executable, "-m", "evaluate", "--policy", "bogus"], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "unknown policy 'bogus'" in proc.stderr and "Traceback" not in proc.stderr


def test_load_policy_raises_one_error_type():
    with pytest.raises(PolicySpecError, match="unknown policy"):
        load_policy("sac")
    assert load_policy("pinv").name == "pinv"


def test_run_episode_trace_matches_info():
    env = gym.make("SpaceManipulator-v0")
    result = run_episode(make_policy("pinv"), env, record=True)
    trace, info = result.trace, result.info
    n = result.steps + 1
    assert result.steps == 100 and trace.t.shape == (n,) and trace.t[-1] == pytest.approx(10.0)
    assert trace.qpos.shape == (n, 6) and trace.q.shape == (n, 3) and trace.tau.shape == (n, 3)
    assert trace.joints.shape == (n, 4, 2) and trace.base_corners.shape == (n, 4, 2) and trace.G.shape == (n, 2, 2)
    assert trace.torque[0] == 0.0 and np.all(np.diff(trace.torque) >= 0.0)
    assert trace.torque[-1] == pytest.approx(info["episode_torque"], rel=1e-12)
    assert np.mean(trace.dme_deviation[1:]) == pytest.approx(info["mean_dme_deviation"], rel=1e-12)
    np.testing.assert_allclose(trace.hand[-1], env.unwrapped.hand_position())
    np.testing.assert_allclose(trace.hand[0], result.start)
    np.testing.assert_allclose(trace.joints[:, 3], trace.hand)
    # Link 1 is 2.5 m long, and the base box is 3.5 m × 1.8 m.
    np.testing.assert_allclose(np.linalg.norm(trace.joints[:, 1] - trace.joints[:, 0], axis=1), 2.5, atol=1e-9)
    sides = np.linalg.norm(np.diff(trace.base_corners[0], axis=0), axis=1)
    np.testing.assert_allclose(sides, [3.5, 1.8, 3.5], atol=1e-9)
    assert np.all(np.linalg.eigvalsh(trace.G) > 0)
    env.close()


def test_ellipse_axes_from_G():
    major, minor, alpha = ellipse_axes(np.diag([4.0, 1.0]))
    assert major == pytest.approx(1.0) and minor == pytest.approx(0.5)
    assert abs(math.cos(alpha)) == pytest.approx(0.0, abs=1e-12)  # major axis along y
    rot = np.array([[math.cos(0.3), -math.sin(0.3)], [math.sin(0.3), math.cos(0.3)]])
    major, minor, alpha = ellipse_axes(rot @ np.diag([1.0, 9.0]) @ rot.T)
    assert (major, minor) == pytest.approx((1.0, 1 / 3)) and alpha == pytest.approx(0.3)


def test_uncached_optimal_task_is_skipped(tmp_path):
    entry = PolicyEntry(spec="optimal", label="optimal",
                        kwargs={"cache_path": str(tmp_path / "empty.json"), "solve_missing": False})
    rows = evaluate([entry], {"reference": [None]}, progress=False)
    assert len(rows) == 1 and rows[0]["status"] == "skipped" and "not in the optimal-control cache" in rows[0]["reason"]
    agg = aggregate(rows)["reference"]["optimal"]
    assert agg["episodes"] == 0 and agg["skipped"] == 1 and agg["torque_median"] is None


def test_gif_of_one_episode(tmp_path):
    from evaluate.animation import write_gif

    path = tmp_path / "episode.gif"
    result = write_gif(make_policy("pinv"), str(path), size=64, every=25)
    assert path.read_bytes()[:6] == b"GIF89a"
    frames = iio.imread(path, index=None)
    assert frames.shape[0] == 5 and frames.shape[1:3] == (64, 64)  # steps 0, 25, 50, 75, 100
    assert frames.std() > 1.0 and not np.array_equal(frames[0], frames[-1])  # the arm moves
    assert result.info["success"]


def test_compare_prints_paired_ratios(tmp_path, capsys):
    from evaluate.compare import main as compare_main

    def row(policy, seed, torque, task="random", success=True):
        return {"policy": policy, "seed": seed, "task": task, "status": "ok", "success": success,
                "episode_torque": torque}

    episodes = [row("pinv", 1, 100.0), row("pinv", 2, 200.0), row("ppo:a", 1, 50.0), row("ppo:a", 2, 300.0, success=False),
                row("ppo:b", 1, 80.0), row("ppo:b", 2, 100.0), row("pinv", None, 10.0, "reference"),
                row("ppo:a", None, 7.0, "reference"), row("ppo:b", None, 9.0, "reference")]
    path = tmp_path / "results.json"
    path.write_text(json.dumps({"episodes": episodes}))
    assert compare_main([str(path), "--baseline", "pinv"]) == 0
    out = capsys.readouterr().out
    assert "0.500 n= 1 (0.700)" in out  # the failed task is not paired
    assert "0.650 n= 2 (0.900)" in out  # median of 0.8 and 0.5
    assert "ppo seeds" in out  # two training seeds' agents
    assert compare_main([str(path), "--baseline", "pinv", "--spread"]) == 0
    spread = capsys.readouterr().out.split("\n\n")[1]
    assert "0.500 0.500   0" in spread  # ppo:a: one paired task, 0.5
    assert "0.770 0.800   0" in spread  # ppo:b: p90 of 0.5 and 0.8 (0.5 + 0.9 × 0.3), none above 1
    with pytest.raises(SystemExit) as exc:
        compare_main([str(path), "--baseline", "optimal"])
    assert exc.value.code == 2


# ------------------------------------------------------------------ files: committed vs run
COMMITTED = ("results.json", "results.csv", "scoreboard.txt")


def test_committed_outputs_are_identical_across_runs(tmp_path):
    """On an unchanged tree a rerun rewrites the same bytes: no time, path, commit or timing in them."""
    args = ["--policy", "pinv", "--policy", "optimal", "--task", "both", "--episodes", "1", "--no-figures", "--quiet"]
    first, second = tmp_path / "a", tmp_path / "b"
    for out in (first, second):
        code, _, stderr = _run_main(args + ["--out", str(out)])
        assert code == 0, stderr
    for name in COMMITTED:
        assert (first / name).read_bytes() == (second / name).read_bytes(), name
    text = (first / "results.json").read_text()
    for forbidden in (REPO, str(tmp_path), "timestamp", "git_commit", "seconds", "argv"):
        assert forbidden not in text, forbidden
    runs = [_run_metadata(out) for out in (first, second)]
    assert runs[0]["out"] != runs[1]["out"] and "timestamp" in runs[0]  # what does differ lives here


def test_run_metadata_is_not_committed():
    proc = subprocess.run(["git", "check-ignore", "-q", "results/run_metadata.json"], cwd=REPO, capture_output=True)
    if proc.returncode == 128:
        pytest.skip("not a git checkout")
    assert proc.returncode == 0, "results/run_metadata.json must be ignored by .gitignore"


def test_a_rendering_failure_costs_only_the_gif(tmp_path, monkeypatch):
    """Results first, then media: with no OpenGL the run still writes its results and exits 0."""
    import mujoco

    import evaluate.animation

    def no_gl(*args, **kwargs):
        raise mujoco.FatalError("an OpenGL platform library has not been loaded into this process")

    monkeypatch.setattr(evaluate.animation, "write_gif", no_gl)
    code, stdout, stderr = _run_main(["--policy", "pinv", "--task", "reference", "--gif", "--no-figures",
                                      "--out", str(tmp_path), "--quiet"])
    assert code == 0
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "gif skipped: FatalError" in lines[0]
    assert "MUJOCO_GL=egl" in lines[0] and "MUJOCO_GL=osmesa" in lines[0] and "libosmesa6" in lines[0]
    for name in COMMITTED:
        assert (tmp_path / name).is_file(), name
    assert _run_metadata(tmp_path)["outputs"]["gif"] is None and "184.62" in stdout


def test_gif_policy_need_not_be_scored(tmp_path, monkeypatch):
    import evaluate.animation

    drawn = []
    monkeypatch.setattr(evaluate.animation, "write_gif", lambda policy, path, **kw: drawn.append((policy.name, path)))
    code, _, stderr = _run_main(["--policy", "pinv", "--gif-policy", "rns", "--task", "reference", "--no-figures",
                                 "--out", str(tmp_path), "--quiet"])
    assert code == 0, stderr
    assert drawn == [("rns", os.path.join(str(tmp_path), "episode_rns.gif"))]


@pytest.mark.parametrize("args, message", [
    (["--seed", "-5"], "--seed -5: seeds are non-negative"),
    (["--seeds", "1000-990"], "empty range"),
    (["--seeds", "1000", "--episodes", "3"], "either as --seeds or as --seed/--episodes"),
    (["--episodes", "many"], "argument --episodes: not an integer"),
    (["--gif-policy", "rns", "--no-gif"], "--gif-policy asks for a GIF and --no-gif for none"),
    (["--task", "moon"], "argument --task: invalid choice"),
    (["--figure-task", "-3"], "--figure-task -3: seeds are non-negative"),
])
def test_bad_arguments_exit_2_with_one_line(args, message, tmp_path):
    code, stdout, stderr = _run_main(args + ["--out", str(tmp_path / "out")])
    assert code == 2
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and lines[0].startswith("python -m evaluate: error:"), stderr
    assert stdout == "" and not (tmp_path / "out").exists()


def test_seed_lists_and_the_help_shows_every_default(tmp_path):
    code, stdout, stderr = _run_main(["--policy", "pinv", "--task", "random", "--seeds", "3,5", "--no-figures",
                                      "--out", str(tmp_path), "--quiet"])
    assert code == 0, stderr
    assert "Random validation tasks (seeds for tuning, not held out) (2 tasks, seeds 3–5)" in stdout
    with open(tmp_path / "results.json") as f:
        assert json.load(f)["metadata"]["seeds"] == {"random": [3, 5]}
    code, help_text, _ = _run_main(["--help"])
    assert code == 0
    for default in ("(default: 100)", "(default: 1000)", "(default: results/ for the main job", "(default: both)", "(default: 2)",
                    "(default: reference)", "(default: pinv, dme, dme-hold, dme-gradient, rns, optimal, ppo"):
        assert default in re.sub(r"(\w-) (\w)", r"\1\2", " ".join(help_text.split())), default  # argparse wraps at hyphens


def test_planning_times_leave_the_rows_for_run_metadata_only():
    """A planner's ms per decision are timings: popped from the rows (results.json regenerates
    byte-identical) and summarised per policy for run_metadata.json: the episodes' first decisions
    apart from the later ones, and each episode's sum."""
    from evaluate.scoreboard import DECISION_MS, decision_times

    rows = [{"policy": "mpc", DECISION_MS: ms, "episode_torque": 1.0}
            for ms in ([100.0, 1.0, 2.0], [300.0, 3.0, 4.0], [200.0, 5.0, 6.0])]
    rows.append({"policy": "pinv", "episode_torque": 2.0})
    times = decision_times(rows)
    assert times == {"mpc": {"first_median_ms": 200.0, "first_max_ms": 300.0, "later_median_ms": 3.5,
                             "later_p99_ms": 5.95, "later_max_ms": 6.0, "episode_median_ms": 211.0,
                             "episode_max_ms": 307.0, "episodes": 3}}
    assert all(DECISION_MS not in row for row in rows)


def test_help_names_every_policy_of_the_registry(capsys):
    from evaluate.__main__ import build_parser
    from policies.registry import POLICIES

    text = " ".join(build_parser().format_help().split())
    for name, (options, _) in POLICIES.items():
        assert (f"{name}[:{options}]" if options else name) in text


def test_a_bad_policy_is_refused_before_mujoco_numba_or_torch_load():
    """The refusal is one line, and the process never imports the heavy packages (what makes it cheap)."""
    code = ("import sys; from evaluate.__main__ import main; rc = main(['--policy', 'nonsense']); "
            "print(rc, sorted(m for m in ('mujoco', 'numba', 'torch', 'stable_baselines3') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert out.stdout.split() == ["2", "[]"], out.stdout + out.stderr
    assert out.stderr.count("\n") == 1 and "unknown policy 'nonsense'" in out.stderr



def test_solve_missing_writes_the_user_cache_and_nothing_in_the_tree(tmp_path):
    """``--solve-missing`` on a task in no cache: solved, scored, stored in the user cache
    ($XDG_CACHE_HOME/space-manipulator/optimal_cache.json); ``git status`` of the tree unchanged."""
    from envs import compiled

    def status() -> str:
        return subprocess.run(["git", "status", "--porcelain", "--untracked-files=all"], cwd=REPO,
                              capture_output=True, text=True, timeout=60).stdout

    before = status()
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "home-cache"), "NUMBA_CACHE_DIR": compiled.cache_dir()}
    out = subprocess.run([sys.executable, "-m", "evaluate", "--policy", "optimal", "--seeds", "9999", "--task",
                          "random", "--solve-missing", "--no-figures", "--quiet", "--workers", "1", "--out",
                          str(tmp_path / "out")], capture_output=True, text=True, timeout=600, cwd=REPO, env=env)
    assert out.returncode == 0, out.stderr
    assert "optimal: phase 1:" in out.stderr and "optimal: solved:" in out.stderr  # progress while it solves
    user_cache = json.loads((tmp_path / "home-cache" / "space-manipulator" / "optimal_cache.json").read_text())
    assert len(user_cache) == 1
    rows = json.loads((tmp_path / "out" / "results.json").read_text())["episodes"]
    assert [r["status"] for r in rows if r["policy"] == "optimal"] == ["ok"]
    assert status() == before
