"""What a fresh machine needs: every import declared, output folders that keep the committed board,
Ctrl-C that stops a run and keeps its episodes, and caches that cannot break a run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from evaluate.__main__ import MAIN_OUT, RUNS_OUT, build_parser, default_out, is_main_job, main
from policies.optimal.cache import CacheError, load_cache, store_results

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _deptry(root: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "deptry", "."], cwd=root, capture_output=True, text=True,
                          timeout=300, env={**os.environ, "NO_COLOR": "1"})


def test_every_import_of_the_packages_is_declared_in_pyproject():
    result = _deptry(REPO)
    assert result.returncode == 0, result.stdout + result.stderr


def test_deptry_fails_on_an_undeclared_import(tmp_path):
    """The check above can fail: a package that imports numba without declaring it is flagged."""
    (tmp_path / "pyproject.toml").write_text(textwrap.dedent("""\
        [project]
        name = "probe"
        version = "0"
        dependencies = ["numpy"]
        """))
    (tmp_path / "probe").mkdir()
    (tmp_path / "probe" / "__init__.py").write_text("import numpy\nimport numba\n")
    result = _deptry(str(tmp_path))
    said = result.stdout + result.stderr
    # DEP001 where numba is not installed at all, DEP003 where another package brought it: both undeclared
    assert result.returncode != 0 and ("DEP001" in said or "DEP003" in said) and "numba" in said, said


# ------------------------------------------------------------------------------------ --out
@pytest.mark.parametrize("argv, main_job", [
    ([], True), (["--workers", "1", "--no-gif"], True), (["--policy", "pinv"], False),
    (["--seeds", "1000-1004"], False), (["--task", "reference"], False), (["--episodes", "5"], False),
    (["--figure-task", "1003"], False)])
def test_only_the_main_job_writes_the_committed_results_folder(argv, main_job):
    args = build_parser().parse_args(argv)
    assert is_main_job(args) is main_job
    out = default_out(args)
    assert (out == MAIN_OUT) is main_job
    if not main_job:
        assert out.startswith(RUNS_OUT + os.sep)


def test_a_small_run_without_out_writes_under_runs_and_says_where(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code = main(["--policy", "pinv", "--task", "reference", "--no-figures", "--quiet", "--workers", "1"])
    assert code == 0
    said = capsys.readouterr().out
    written = sorted((tmp_path / RUNS_OUT).iterdir())
    assert len(written) == 1 and (written[0] / "results.json").is_file()
    assert str(written[0].relative_to(tmp_path)) in said
    assert not (tmp_path / MAIN_OUT).exists()


# ------------------------------------------------------------------------------------ Ctrl-C
def test_ctrl_c_stops_a_two_worker_run_and_writes_the_partial_board(tmp_path):
    """SIGINT to the process group (a terminal's Ctrl-C) on a 400-episode run: exit 130 within seconds,
    the finished episodes on a board that says it is partial."""
    out = tmp_path / "board"
    command = [sys.executable, "-m", "evaluate", "--policy", "pinv", "--policy", "rns", "--task", "random",
               "--seeds", "0-199", "--workers", "2", "--no-figures", "--out", str(out)]
    # SIGINT's default action in the child, as a terminal's foreground job has it (a shell's background
    # job, or a CI runner, may start the tests with SIGINT ignored, which the child would inherit)
    process = subprocess.Popen(command, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               start_new_session=True, env={**os.environ, "PYTHONPATH": REPO},
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 240
    seen = ""
    while time.monotonic() < deadline:  # wait until episodes finish (the workers have started)
        seen += os.read(process.stderr.fileno(), 4096).decode(errors="replace")
        if any(f"| {n}/400" in seen for n in range(8, 40)):
            break
    else:
        process.kill()
        pytest.fail(f"no episode finished in 240 s: {seen[-500:]}")
    os.killpg(process.pid, signal.SIGINT)
    interrupted = time.monotonic()
    try:
        _, stderr = process.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        process.kill()
        pytest.fail("still running 30 s after Ctrl-C")
    assert process.returncode == 130, stderr[-2000:]
    assert time.monotonic() - interrupted < 15
    assert "Traceback" not in stderr and "partial board" in stderr
    with open(out / "results.json") as f:
        report = json.load(f)
    finished = report["metadata"]["episodes_finished"]
    assert report["metadata"]["partial"] is True and 0 < finished < 400 == report["metadata"]["episodes_asked"]
    assert len(report["episodes"]) == finished
    assert (out / "scoreboard.txt").read_text().startswith("PARTIAL")


def test_a_long_run_says_how_many_episodes_and_how_long_before_it_starts(tmp_path, monkeypatch, capsys):
    import evaluate.__main__ as cli

    episodes, seconds = cli.run_estimate(["pinv", "mpc"], 99_000, 2)
    assert episodes == 198_000 and seconds == pytest.approx(99_000 * (cli.TYPICAL_SECONDS + cli.EPISODE_SECONDS["mpc"]) / 2)
    monkeypatch.setattr(cli, "LONG_RUN_SECONDS", 0.0)
    assert main(["--policy", "pinv", "--task", "reference", "--no-figures", "--quiet", "--workers", "1",
                 "--out", str(tmp_path)]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("1 episodes on 1 workers: about") and "Ctrl-C" in first


# ------------------------------------------------------------------------------------ caches
def _entry(key: str, seed: int | None) -> dict:
    return {"task_key": key, "seed": seed, "n_coef": 2, "coefficients": [0.0, 0.0], "episode_torque": 100.0,
            "pinv_torque": 120.0, "success": True, "restart_kind": "zero", "twin_torque": 100.0,
            "base_attitude_change": 0.1}


def test_a_user_cache_that_does_not_parse_is_one_warning_and_empty(tmp_path, capsys):
    path = tmp_path / "optimal_cache.json"
    path.write_text("{bad json")
    assert load_cache(str(path), strict=False) == {}
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0] and err[0].startswith("warning:")
    with pytest.raises(CacheError, match="does not parse"):
        load_cache(str(path))  # the shipped cache: strict


def test_entries_of_an_older_layout_are_left_out_of_a_user_cache(tmp_path, capsys):
    path = tmp_path / "optimal_cache.json"
    old = {"episode_torque": 90.0, "coefficients": [0.1]}
    path.write_text(json.dumps({"aaaa": _entry("aaaa", 1000), "bbbb": old}))
    assert list(load_cache(str(path), strict=False)) == ["aaaa"]
    assert "1 entries" in capsys.readouterr().err
    with pytest.raises(CacheError, match="older layout"):
        load_cache(str(path))


def test_storing_into_an_unreadable_user_cache_keeps_the_old_file(tmp_path):
    from policies.optimal.cache import CachedProfile

    path = tmp_path / "optimal_cache.json"
    path.write_text("{bad json")
    store_results(str(path), [CachedProfile(**_entry("cccc", None))])
    assert (tmp_path / "optimal_cache.json.unreadable").read_text() == "{bad json"
    assert list(load_cache(str(path))) == ["cccc"]


def test_evaluate_with_a_corrupt_user_cache_warns_once_and_runs(tmp_path, monkeypatch, capsys):
    cache_home = tmp_path / "cache"
    (cache_home / "space-manipulator").mkdir(parents=True)
    (cache_home / "space-manipulator" / "optimal_cache.json").write_text("{bad json")
    monkeypatch.setenv("XDG_CACHE_HOME", str(cache_home))
    code = main(["--policy", "optimal", "--task", "reference", "--solve-missing", "--no-figures", "--quiet",
                 "--workers", "1", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 0, err
    assert sum("optimal_cache.json does not parse" in line for line in err.splitlines()) == 1


def test_solve_optimal_compare_with_a_cache_without_seeds_says_why_in_one_line(tmp_path):
    old = tmp_path / "old.json"
    old.write_text(json.dumps({"10f3d9042ec0a17e": {"episode_torque": 112.0, "coefficients": [0.0]}}))
    result = subprocess.run([sys.executable, "-m", "policies.solve_optimal", "--report", "--compare", str(old)],
                            cwd=tmp_path, capture_output=True, text=True, timeout=120,
                            env={**os.environ, "PYTHONPATH": REPO})
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert result.stderr.strip().splitlines()[-1].endswith("no task key is in both)")


def test_solve_optimal_compare_matches_by_seed():
    from policies.solve_optimal import comparison

    new = {"k1": _entry("k1", None), "k2": _entry("k2", 1000)}
    old = {"x1": {**_entry("x1", None), "episode_torque": 200.0}, "x2": _entry("x2", 1000)}
    c = comparison(new, old)
    assert c["matched_by"] == "seed" and c["tasks"] == 2 and c["min_ratio"] == 0.5 and c["max_ratio"] == 1.0


def test_ci_runs_the_readme_test_command_and_builds_a_fresh_venv():
    with open(os.path.join(REPO, ".ci", "run")) as f:
        ci = f.read()
    with open(os.path.join(REPO, "README.md")) as f:
        readme = f.read()
    command = next(line for line in ci.splitlines() if line.startswith("pip install torch"))
    assert command in readme, "the README's test command and .ci/run's differ"
    assert "python3 -m venv \"$WORK/venv\"" in ci and "mktemp -d" in ci
    assert "-c constraints.txt" in command and os.path.isfile(os.path.join(REPO, "constraints.txt"))
