"""policies.optimal and ``python -m policies.solve_optimal``: the batched L-BFGS, the solver on
the twin, the shipped cache replayed in MuJoCo, and the command line (in-process and on Ray).

Solves here use short episodes (``duration`` 1–2 s) and small restart counts, so each takes a
fraction of a second; the production settings are measured by ``python -m evaluate.benchmark --solver``.
"""

from __future__ import annotations

import json
import os

import gymnasium as gym
import numpy as np
import pytest

from envs.settings import EnvSettings
from envs.seeds import SCOREBOARD_SEEDS, TRAINING_SEED_START, VALIDATION_SEEDS
from envs.twin import Twin
from policies import profile_set
from policies.base import rollout
from policies.optimal import (
    DEFAULT_CACHE,
    BatchedLBFGS,
    ProfileSolver,
    SolverConfig,
    load_cache,
    measure,
    replay,
    task_key,
    task_key_for,
)
from policies.pinv import PseudoInverse

#: A tiny solver for command-line runs: 2 restarts, 3 coarse evaluations, no exact-twin refinement.
TINY = ["--env-kwargs", "duration:1.0", "--n-coef", "4", "--restarts", "2", "--keep", "1",
        "--coarse-evals", "3", "--fine-evals", "0"]
T0 = TRAINING_SEED_START


# ----------------------------------------------------------------------------- BatchedLBFGS
N, BOUND = 5, 1.5
_RNG = np.random.default_rng(0)
#: Rows: quadratics Σ s_i (x_i − x*_i)² of scale 1, 100 and 0.1–100 (condition 1000), one whose
#: minimum lies outside the box, and Rosenbrock's function (minimum at 1, the hard row).
CENTRES = np.vstack([_RNG.uniform(-0.5, 0.5, (3, N)), [[2.0, -3.0, 0.2, 0.1, 0.0]]])
SCALES = np.vstack([np.ones(N), 100 * np.ones(N), np.logspace(-1, 2, N), np.ones(N)])
ROSENBROCK = 4
OPTIMA = np.vstack([np.clip(CENTRES, -BOUND, BOUND), np.ones((1, N))])


def _objective(x: np.ndarray, rows: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """f [B] and ∇f [B×N] (analytic) of the problems ``rows`` at x [B×N]."""
    f, g = np.zeros(len(rows)), np.zeros_like(x)
    for i, r in enumerate(rows):
        if r == ROSENBROCK:
            a, b = x[i, :-1], x[i, 1:]
            f[i] = (100 * (b - a**2) ** 2 + (1 - a) ** 2).sum()
            g[i, :-1] += -400 * a * (b - a**2) - 2 * (1 - a)
            g[i, 1:] += 200 * (b - a**2)
        else:
            f[i] = (SCALES[r] * (x[i] - CENTRES[r]) ** 2).sum()
            g[i] = 2 * SCALES[r] * (x[i] - CENTRES[r])
    return f, g


def _run_lbfgs(rows: list[int], evals: int, fail_first: dict[int, int] | None = None
               ) -> tuple[BatchedLBFGS, list[np.ndarray], list[np.ndarray]]:
    """Minimize from 0; row i's first ``fail_first[i]`` trials return NaN. Returns the optimizer,
    its accepted points and objectives after every evaluation."""
    x0 = np.zeros((len(rows), N))
    opt = BatchedLBFGS(x0, *_objective(x0, rows), bound=BOUND)
    xs, fs, trials = [], [], np.zeros(len(rows), dtype=np.int64)
    for _ in range(evals):
        x = opt.ask()
        assert (np.abs(x) <= BOUND).all()  # the box holds at every trial, not only at the end
        f, g = _objective(x, rows)
        for i, k in (fail_first or {}).items():
            if trials[i] < k:
                f[i], g[i] = float("nan"), float("nan")
        trials += 1
        opt.tell(f, g)
        xs.append(opt.x.copy())
        fs.append(opt.f.copy())
    return opt, xs, fs


def test_batched_lbfgs_converges_row_by_row_within_the_box():
    """Every row reaches its own optimum (the box's corner-clamped one for the row whose minimum
    lies outside), each at its own pace: the quadratics in ≤ 30 evaluations, Rosenbrock in ≤ 100.
    Accepted objectives never increase."""
    opt, xs, fs = _run_lbfgs(list(range(5)), 120)
    err = np.stack([np.abs(x - OPTIMA).max(1) for x in xs])  # [evals × rows]
    assert (err[-1] < 1e-8).all(), err[-1]
    converged_at = [int(np.flatnonzero(err[:, r] < 1e-8)[0]) for r in range(5)]
    assert max(converged_at[:4]) <= 30 and converged_at[ROSENBROCK] <= 100, converged_at
    assert converged_at[ROSENBROCK] > 2 * max(converged_at[:4])  # it is the hard row
    f = np.stack(fs)
    assert (f[1:] <= f[:-1]).all()
    assert (np.abs(opt.x[3]) == BOUND).sum() == 2  # two coordinates held at the bound


def test_batched_lbfgs_rows_do_not_wait_for_each_other():
    """The easy rows' iterates are the same, bit for bit, with or without the hard row (and
    a row whose first trials are NaN) in the batch; the NaN row backtracks and converges."""
    _, alone, _ = _run_lbfgs([0, 1, 2], 40)
    _, mixed, _ = _run_lbfgs([ROSENBROCK, 0, 3, 1, 2], 40, fail_first={2: 3})
    for a, m in zip(alone, mixed):
        np.testing.assert_array_equal(a, m[[1, 3, 4]])
    assert np.isfinite(mixed[-1]).all()
    assert np.abs(mixed[-1][2] - OPTIMA[3]).max() < 1e-8  # the NaN row, after 3 rejected trials
    assert not np.array_equal(mixed[2][2], mixed[-1][2]) and not mixed[2][2].any()


# ----------------------------------------------------------------------------- the solver
@pytest.fixture(scope="module")
def short_solve():
    """Three validation tasks of 2 s solved with 5 restarts, measured in MuJoCo."""
    env = gym.make("envs:SpaceManipulator-v0", task="random", duration=2.0).unwrapped
    config = SolverConfig(n_coef=6, restarts=5, coarse_evals=20, keep=2, fine_evals=1)
    solver = ProfileSolver(Twin.from_env(env), config)
    seeds = [VALIDATION_SEEDS[21], VALIDATION_SEEDS[22], VALIDATION_SEEDS[23]]
    solutions = solver.solve(solver.fine.tasks_from_seeds(seeds), task_seeds=seeds)
    measured = []
    for seed, solution in zip(seeds, solutions):
        env.reset(seed=seed)
        measured.append(measure(env, solution, seed))
    yield env, solver, seeds, solutions, measured
    env.close()


def test_solver_beats_the_zero_profile_in_mujoco(short_solve):
    """The best restart succeeds in the twin and in the MuJoCo replay, and costs less torque
    than the zero action (pinv) there; the replay measures what the twin predicted."""
    env, _, seeds, solutions, measured = short_solve
    for seed, solution, result in zip(seeds, solutions, measured):
        assert solution.twin_success and result.success, seed
        assert result.episode_torque < 0.97 * result.pinv_torque, (seed, result.ratio)
        assert result.task_key == task_key_for(seed, duration=2.0)
        assert abs(result.twin_torque / result.episode_torque - 1) < 1e-2  # 2 s episodes: a faster arm, more lag
        assert solution.kind == ("zero", "rns", "random", "random", "random")[solution.restart]
        # the candidates are sorted: successful first, then by twin torque
        keys = [(not ok, torque) for _, torque, ok, _, _ in solution.candidates]
        assert keys == sorted(keys) and solution.twin_torque == solution.candidates[0][1]
        env.reset(seed=seed)
        assert replay(env, np.array(result.coefficients))["episode_torque"] == result.episode_torque


def test_solver_results_do_not_depend_on_the_batch():
    """A task solved alone, or among others in another order, gets the same profile: its
    random starts are seeded by its own seed (``task_seeds``), and the rows never mix: bit for bit."""
    solver = ProfileSolver(Twin(EnvSettings(duration=1.0)), SolverConfig(n_coef=5, restarts=4, coarse_evals=12,
                                                                         fine_evals=0))
    seeds = [VALIDATION_SEEDS[31], VALIDATION_SEEDS[32], VALIDATION_SEEDS[33]]
    together = solver.solve(solver.fine.tasks_from_seeds(seeds), task_seeds=seeds)
    alone = solver.solve(solver.fine.tasks_from_seeds([seeds[2], seeds[0]]), task_seeds=[seeds[2], seeds[0]])
    for solution, expected in zip(alone, [together[2], together[0]]):
        np.testing.assert_array_equal(solution.coefficients, expected.coefficients)
        assert (solution.restart, solution.kind) == (expected.restart, expected.kind)
        assert solution.twin_torque == expected.twin_torque
    assert len({s.restart for s in together}) > 1 or len({tuple(s.coefficients) for s in together}) == 3
    # another seed draws other random starts, the same zero and rns ones
    tasks = solver.fine.tasks_from_seeds(seeds[:1])
    starts_a, kinds = solver.starts(tasks, task_seeds=seeds[:1])
    starts_b, _ = solver.starts(tasks, task_seeds=[seeds[1]])
    assert kinds == ["zero", "rns", "random", "random"]
    assert np.array_equal(starts_a[:, :2], starts_b[:, :2]) and not np.array_equal(starts_a[:, 2:], starts_b[:, 2:])
    assert not starts_a[0, 0].any() and np.abs(starts_a[0, 1]).max() > 0.01


def test_measure_stores_the_first_candidate_whose_replay_succeeds(monkeypatch):
    """If the best candidate fails in MuJoCo, the next one is stored with its own kind and twin
    torque; if every one fails, the best one, marked unsuccessful."""
    import policies.optimal as optimal
    import policies.optimal.cache as cache

    env = gym.make("envs:SpaceManipulator-v0", task="random", duration=1.0).unwrapped
    env.reset(seed=T0)
    candidates = [(np.zeros(4), 10.0, True, 0, "zero"), (np.full(4, 0.1), 11.0, True, 3, "random")]
    solution = optimal.Solution(np.zeros(4), 10.0, True, 0, "zero", candidates=candidates)
    calls = []

    def fake_replay(env_, coefficients, outcomes):
        calls.append(float(coefficients[0]))
        return {"success": outcomes[len(calls) - 1], "episode_torque": 100.0 + len(calls), "base_attitude_change": 0.0}

    monkeypatch.setattr(cache, "replay", lambda e, c: fake_replay(e, c, [False, True]))
    result = measure(env, solution, T0)
    assert calls == [0.0, 0.1] and result.success and result.episode_torque == 102.0
    assert (result.restart_kind, result.twin_torque, result.coefficients) == ("random", 11.0, [0.1] * 4)
    calls.clear()
    monkeypatch.setattr(cache, "replay", lambda e, c: fake_replay(e, c, [False, False]))
    result = measure(env, solution, T0)
    assert calls == [0.0, 0.1] and not result.success and result.episode_torque == 101.0
    assert (result.restart_kind, result.twin_torque, result.coefficients) == ("zero", 10.0, [0.0] * 4)
    task = {"q0": env.task.q0.copy(), "target": env.task.target.copy()}
    assert result.pinv_torque == rollout(env, PseudoInverse(), task)["episode_torque"]


# ----------------------------------------------------------------------------- the shipped cache
def _cached_tasks() -> dict[str, int | None]:
    """{task key: seed} of the scoreboard's tasks under the env's default settings."""
    return {task_key_for(seed): seed for seed in [None, *SCOREBOARD_SEEDS]}


def test_cached_optima_replay_to_their_stored_torque():
    """Every cache entry belongs to a scoreboard task (the reference task or seeds 1000–1099),
    and the reference task and every fourth scoreboard seed in it replay in MuJoCo to the
    stored ``episode_torque`` (1e-9 relative) and success."""
    cache = load_cache(DEFAULT_CACHE)
    assert cache, f"{DEFAULT_CACHE} is empty: run python -m policies.solve_optimal"
    tasks = _cached_tasks()
    unknown = sorted(set(cache) - set(tasks))
    assert not unknown, f"cache entries for no scoreboard task: {unknown}"
    chosen = [key for key in cache if tasks[key] is None or (tasks[key] - SCOREBOARD_SEEDS.start) % 4 == 0]
    assert any(tasks[key] is None for key in chosen) and len(chosen) >= min(len(cache), 2)
    envs_ = {task: gym.make("envs:SpaceManipulator-v0", task=task).unwrapped for task in ("reference", "random")}
    for key in chosen:
        entry, seed = cache[key], tasks[key]
        env = envs_["reference" if seed is None else "random"]
        env.reset(seed=seed)
        assert task_key(env) == key
        assert entry.get("seed", seed) == seed
        assert len(entry["coefficients"]) == entry["n_coef"]
        info = replay(env, np.asarray(entry["coefficients"]))
        assert info["episode_torque"] == pytest.approx(entry["episode_torque"], rel=1e-9), seed
        assert info["success"] == entry["success"] is True, seed
        if "pinv_torque" in entry:
            assert entry["episode_torque"] < entry["pinv_torque"]


# ----------------------------------------------------------------------------- the command line
def _main(argv: list[str], capsys) -> tuple[int, str, str]:
    from policies.solve_optimal import main

    rc = main(argv)
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_dataset_generation_resumes_and_shards(tmp_path, capsys):
    """A second run over a wider range solves only the new seeds and leaves the existing parts
    unchanged; another seed range (a shard) adds its own part; ``--report`` sums the set up."""
    folder = str(tmp_path / "set")
    rc, out, _ = _main(["--dataset", folder, "--seeds", f"{T0}-{T0 + 1}", "--chunk", "2", *TINY], capsys)
    assert rc == 0 and "2 tasks to solve (0 already solved)" in out
    first = profile_set.load(folder)
    part = os.path.join(folder, f"seeds_{T0}-{T0 + 1}.npz")
    stamp = os.stat(part).st_mtime_ns
    rc, out, _ = _main(["--dataset", folder, "--seeds", f"{T0}-{T0 + 2}", "--chunk", "2", *TINY], capsys)
    assert rc == 0 and "1 tasks to solve (2 already solved)" in out
    assert os.stat(part).st_mtime_ns == stamp
    rc, out, _ = _main(["--dataset", folder, "--seeds", f"{T0 + 7}", *TINY], capsys)  # a shard elsewhere
    assert rc == 0 and "1 tasks to solve (0 already solved)" in out
    rc, out, _ = _main(["--dataset", folder, "--seeds", f"{T0}-{T0 + 2}", *TINY], capsys)
    assert rc == 0 and "0 tasks to solve (3 already solved)" in out
    data = profile_set.load(folder)
    assert data.seed.tolist() == [T0, T0 + 1, T0 + 2, T0 + 7]
    parts = [f"seeds_{T0}-{T0 + 1}.npz", f"seeds_{T0 + 2}-{T0 + 2}.npz", f"seeds_{T0 + 7}-{T0 + 7}.npz"]
    assert sorted(os.listdir(folder)) == sorted(["meta.json", *parts])
    np.testing.assert_array_equal(data.coefficients[:2], first.coefficients)
    assert data.coefficients.shape == (4, 4) and data.success.all() and (data.pinv_torque > 0).all()
    meta = json.load(open(os.path.join(folder, "meta.json")))
    assert meta["env_kwargs"] == {"duration": 1.0} and meta["solver"]["n_coef"] == 4
    # each stored torque is a MuJoCo replay of the stored profile
    env = gym.make("envs:SpaceManipulator-v0", task="random", duration=1.0).unwrapped
    env.reset(seed=T0 + 7)
    assert replay(env, data.coefficients[3])["episode_torque"] == data.episode_torque[3]
    rc, out, _ = _main(["--report", "--dataset", folder], capsys)
    assert rc == 0 and out.startswith(f"{folder}: 4 tasks, 4 successful; optimum / pinv median 0.")


def test_cache_run_and_report(tmp_path, capsys):
    """The cache path on the reference task alone (``--seeds ''``): stored, then skipped."""
    cache = str(tmp_path / "cache.json")
    rc, out, _ = _main(["--cache", cache, "--seeds", "", *TINY], capsys)
    assert rc == 0 and "1 tasks to solve (0 already solved)" in out
    entry = next(iter(load_cache(cache).values()))
    assert entry["seed"] is None and entry["task_key"] == task_key_for(None, duration=1.0) and entry["success"]
    rc, out, _ = _main(["--cache", cache, "--seeds", "", *TINY], capsys)
    assert rc == 0 and "0 tasks to solve (1 already solved)" in out
    rc, out, _ = _main(["--report", "--cache", cache], capsys)
    assert rc == 0 and out.startswith(f"{cache}: 1 tasks, 1 successful")
    # --compare: against a copy whose torque is 10 % higher, the cache's ratio is 1/1.1
    old = load_cache(cache)
    for entry in old.values():
        entry["episode_torque"] *= 1.1
    with open(tmp_path / "old.json", "w") as f:
        json.dump(old, f)
    rc, out, _ = _main(["--report", "--cache", cache, "--compare", str(tmp_path / "old.json")], capsys)
    assert rc == 0 and "1 shared tasks (matched by seed), torque ratio median 0.909 (min 0.909, max 0.909), 0 worse (0 by more than 0.1 %); 1/1 replays" in out
    rc, _, err = _main(["--report", "--cache", cache, "--compare", str(tmp_path / "none.json")], capsys)
    assert rc == 2 and "--compare: no cache at" in err


@pytest.mark.parametrize("argv, message", [
    (["--dataset", "{tmp}/d", "--seeds", "9990-10001"], "never evaluation seeds"),
    (["--dataset", "{tmp}/d"], "--dataset needs --seeds"),
    (["--seeds", "10000"], "the scoreboard cache holds evaluation seeds"),
    (["--seeds", "5"], "the scoreboard cache holds evaluation seeds"),
    (["--seeds", "1000-x"], "bad seed list"),
    (["--seeds", "9-3"], "empty range"),
    (["--chunk", "0"], "--chunk and --workers must be at least 1"),
    (["--workers", "0"], "--chunk and --workers must be at least 1"),
    (["--chunk", "x"], "argument --chunk: invalid int value"),
    (["--restarts", "1"], "need restarts ≥ 2"),
    (["--n-coef", "3"], "n_coef must be at least 4"),
    (["--env-kwargs", "duration:-1"], "duration must be a positive finite number"),
    (["--env-kwargs", "durration:2"], "SpaceManipulator-v0 has no setting 'durration'"),
    (["--env-kwargs", "task:random"], "must not set the task"),
    (["--env-kwargs", "action_mode:path"], "a path-mode solve writes a --dataset"),
    (["--report", "--cache", "{tmp}/none.json"], "no solved tasks"),
    (["--report", "--dataset", "{tmp}"], "no solved tasks"),
])
def test_bad_input_exits_2_with_one_line(argv, message, tmp_path, capsys):
    rc, out, err = _main([a.format(tmp=tmp_path) for a in argv], capsys)
    assert rc == 2 and message in err, err
    assert len(err.strip().splitlines()) == 1 and err.startswith("python -m policies.solve_optimal: error: ")
    assert not os.path.exists(tmp_path / "d") and not os.path.exists(tmp_path / "none.json")


def test_a_dataset_folder_refuses_other_settings(tmp_path, capsys):
    folder = str(tmp_path / "set")
    assert _main(["--dataset", folder, "--seeds", f"{T0}", *TINY], capsys)[0] == 0
    before = sorted(os.listdir(folder))
    for other in (["--n-coef", "5"], ["--env-kwargs", "duration:1.5"]):
        rc, _, err = _main(["--dataset", folder, "--seeds", f"{T0 + 1}", *TINY, *other], capsys)
        assert rc == 2 and "was solved with other settings" in err and len(err.strip().splitlines()) == 1
    assert sorted(os.listdir(folder)) == before


# ----------------------------------------------------------------------------- Ray
def test_ray_runs_give_the_in_process_results(tmp_path, tmp_path_factory, capsys):
    """The same command on a local Ray cluster of 2 CPUs (``--ray-address``, chunks
    run by ``run_jobs`` as Ray tasks) writes the in-process run's training set exactly."""
    ray = pytest.importorskip("ray")
    seeds = ["--seeds", f"{T0 + 20}-{T0 + 22}", "--chunk", "2", *TINY]
    in_process = str(tmp_path / "in_process")
    assert _main(["--dataset", in_process, *seeds], capsys)[0] == 0
    ray.init(num_cpus=2, include_dashboard=False, object_store_memory=80 * 2**20, log_to_driver=False,
             _temp_dir=str(tmp_path_factory.mktemp("ray")))  # a short path (Ray's sockets), in pytest's temp
    try:
        @ray.remote
        def where() -> str:
            import policies
            return policies.__file__

        import policies
        assert ray.get(where.remote()) == policies.__file__  # the workers run this checkout
        distributed = str(tmp_path / "ray")
        rc, out, _ = _main(["--dataset", distributed, "--ray-address", ray.get_runtime_context().gcs_address, *seeds],
                           capsys)
        assert rc == 0 and "3/3 tasks" in out
    finally:
        ray.shutdown()
    assert sorted(os.listdir(in_process)) == sorted(os.listdir(distributed)) == \
        ["meta.json", f"seeds_{T0 + 20}-{T0 + 21}.npz", f"seeds_{T0 + 22}-{T0 + 22}.npz"]
    a, b = profile_set.load(in_process), profile_set.load(distributed)
    assert a.seed.tolist() == [T0 + 20, T0 + 21, T0 + 22]
    for name in profile_set.FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
