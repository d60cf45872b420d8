"""``python -m policies.limit.build``: the limit cache, every task's OCP solved and replayed in MuJoCo.

    python -m policies.limit.build                                  # the shipped cache: reference + 1000-1099
    python -m policies.limit.build --problems tube,exact --workers 2
    python -m policies.limit.build --problems tube --seeds 0-19 --cache /tmp/validation.json
    python -m policies.limit.build --ray-address auto               # the tasks on a Ray cluster
    python -m policies.limit.build --report                         # what the cache holds

Each (problem, task) is one job (:func:`solve_entry`): the OCP warm-started from pinv's and the cache's
MuJoCo trajectories, the better solution's torques rounded to the stored decimals and replayed in MuJoCo.
Jobs run in ``--workers`` processes or as Ray tasks (``pip install -e ".[distributed]"``); results are the
same either way. The cache is written after every job, so an interrupted build keeps what it solved, and a
rerun skips the (problem, task) pairs it already holds under the same options (``--resolve``: solve them
again). Times are IPOPT's CPU seconds in the job's process (one core), summed over its warm starts.
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, Iterator, Sequence

from envs.cli import DefaultsFormatter, OneLineParser, parse_args, refuse, single_threaded

PROG = "python -m policies.limit.build"
Job = tuple  # (problem name, seed or None for the reference task)

_ENVS: dict[Any, Any] = {}


def _env(settings: Any) -> Any:
    if settings not in _ENVS:
        import gymnasium as gym

        import envs

        _ENVS[settings] = gym.make(envs.ENV_ID, settings=settings)
    return _ENVS[settings]


def solve_entry(problem: Any, seed: int | None) -> dict[str, Any]:
    """``problem`` (a name or a ``LimitConfig``, as :func:`solve_task_entry`'s) on task ``seed`` (None: the
    reference task) of the default env: the cache's entry."""
    from envs.settings import EnvSettings

    env = _env(EnvSettings(task="reference" if seed is None else "random"))
    env.reset(seed=seed)
    return solve_task_entry(problem, env.unwrapped.replay_options(), seed)


def solve_task_entry(problem: Any, options: dict[str, Any], seed: int | None = None, settings: Any = None
                     ) -> dict[str, Any]:
    """``problem`` (a name, ``policies.limit.cache.problem_config``, or a ``LimitConfig``) on the task
    ``options`` (``env.replay_options()`` form) under ``settings`` (an ``EnvSettings``, default: the defaults;
    taken without model error and in the null-speed mode, whose policies warm-start the OCP): the cache's
    entry (:mod:`policies.limit.cache`)."""
    single_threaded()
    import numpy as np

    from envs.settings import EnvSettings
    from policies.limit.cache import TORQUE_DECIMALS, problem_config
    from policies.limit.ocp import solve_task
    from policies.limit.replay import replay_torques
    from policies.optimal.cache import task_key

    settings = (settings or EnvSettings()).nominal().replace(action_mode="null_speed")
    env = _env(settings)
    env.reset(options=options)
    key = task_key(env, "nominal")
    result = solve_task(env, options, problem_config(problem) if isinstance(problem, str) else problem)
    torques = np.round(result.solution.torques, TORQUE_DECIMALS)
    replay = replay_torques(env, torques, options)  # the stored torques' own replay
    s = result.solution
    return {"task_key": key, "seed": seed, "torques": torques.tolist(), "episode_torque": replay.episode_torque,
            "replay": replay.as_dict(), "pinv_torque": result.warm_torques.get("pinv"),
            "optimal_torque": result.warm_torques.get("optimal"), "objective": s.objective,
            "drift": replay.episode_torque / s.objective - 1.0, "state_drift": result.state_drift,
            "status": s.status, "converged": s.converged, "warm_start": s.warm_start, "iterations": s.iterations,
            "cpu_time": sum(t["cpu_time"] for t in result.tried.values()),
            "solve_time": sum(t["solve_time"] for t in result.tried.values()), "tried": result.tried}


def _solve_job(job: Job) -> dict[str, Any]:
    return {"problem": job[0], **solve_entry(*job)}


def run_jobs(jobs: Sequence[Job], workers: int, ray_address: str | None) -> Iterator[dict[str, Any]]:
    """Each job's entry (with its ``problem``) as it finishes: in this process, a process pool, or on Ray."""
    if ray_address:
        import ray

        ray.init(address=ray_address, ignore_reinit_error=True, log_to_driver=False)
        remote = ray.remote(num_cpus=1)(_solve_job)
        pending = [remote.remote(job) for job in jobs]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    elif workers > 1:
        import multiprocessing

        with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = [pool.submit(_solve_job, job) for job in jobs]
            try:
                for future in as_completed(futures):
                    yield future.result()
            finally:  # interrupted: the queued jobs go, the workers finish the one each has
                for future in futures:
                    future.cancel()
    else:
        for job in jobs:
            yield _solve_job(job)


def report(problems: dict[str, dict[str, Any]]) -> str:
    """Per problem, over every task it holds: tasks, successes, limit / pinv and limit / cache (median, range),
    drift, CPU time per task (``policies.limit.cache.entries_summary``)."""
    from policies.limit.cache import entries_summary

    lines = []
    for name, problem in problems.items():
        if not problem["tasks"]:
            continue
        c = entries_summary(list(problem["tasks"].values()))
        p, k, cpu = c["limit_over_pinv"], c["limit_over_cache"], c["cpu_per_task_s"]
        lines.append(
            f"{name:9s} {c['tasks']:3d} tasks, {c['successes']} succeed in MuJoCo; limit/pinv median {p['median']:.4f} "
            f"({p['min']:.4f}–{p['max']:.4f}); limit/cache median {k['median']:.4f} ({k['min']:.4f}–{k['max']:.4f}, "
            f"{c['above_cache']} above 1); |replay/OCP − 1| max {c['max_abs_drift']:.1e}; CPU s per task median "
            f"{cpu['median']:.1f}, max {cpu['max']:.1f}, total {c['cpu_total_min']:.1f} min; "
            f"{c['tasks'] - c['converged']} not converged")
    return "\n".join(lines) if lines else "the cache holds no task"


def build_parser() -> argparse.ArgumentParser:
    from policies.limit.cache import DEFAULT_CACHE

    p = OneLineParser(prog=PROG, description=__doc__.split("\n\n")[0], formatter_class=DefaultsFormatter)
    p.add_argument("--problems", default=None,
                   help="comma-separated problems (tube, exact, tube@L; default: the shipped cache's)")
    p.add_argument("--seeds", default="1000-1099", help="random tasks' seeds, e.g. '0-19'")
    p.add_argument("--no-reference", action="store_true", help="leave out the reference task")
    p.add_argument("--cache", default=DEFAULT_CACHE, help="the cache file to add to")
    p.add_argument("--workers", type=int, default=1, help="processes (one job each at a time)")
    p.add_argument("--ray-address", default=None, help="run the jobs on a Ray cluster ('auto', 'local' or ADDRESS)")
    p.add_argument("--resolve", action="store_true", help="solve pairs the cache already holds again")
    p.add_argument("--report", action="store_true", help="print what the cache holds and exit")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(build_parser(), argv)
    if isinstance(args, int):
        return args
    from envs.seeds import parse_seeds
    from policies.limit.cache import LimitCacheError, config_dict, problem_config, read, shipped_problems, write

    try:
        problems = read(args.cache)
    except LimitCacheError as err:
        return refuse(PROG, str(err))
    if args.report:
        print(report(problems))
        return 0
    names = shipped_problems() if args.problems is None else [n.strip() for n in args.problems.split(",") if n.strip()]
    try:
        configs = {name: config_dict(problem_config(name)) for name in names}
        seeds: list[int | None] = ([] if args.no_reference else [None]) + list(parse_seeds(args.seeds))
    except ValueError as err:
        return refuse(PROG, str(err))
    if args.workers < 1:
        return refuse(PROG, f"--workers must be ≥ 1, got {args.workers}")
    if args.ray_address:
        try:
            import ray  # noqa: F401
        except ImportError:
            return refuse(PROG, '--ray-address needs Ray: pip install -e ".[distributed]"')
    if not seeds:
        return refuse(PROG, "no task: --seeds is empty and --no-reference is set")
    single_threaded()
    from policies.optimal.cache import task_key_for

    keys = {seed: task_key_for(seed) for seed in seeds}
    jobs = []
    for name in names:
        held = problems.get(name, {})
        same = held.get("config") == configs[name]
        done = set(held.get("tasks", {})) if same and not args.resolve else set()
        if held and not same:
            print(f"{name}: the cache holds it under other options; its tasks are solved again", flush=True)
            problems[name] = {"config": configs[name], "tasks": {}}
            write(args.cache, problems)
        jobs += [(name, seed) for seed in seeds if keys[seed] not in done]
    print(f"{len(jobs)} jobs ({', '.join(names)}; {len(seeds)} tasks each, the held ones skipped) on "
          f"{'Ray' if args.ray_address else f'{args.workers} worker(s)'} into {args.cache}", flush=True)
    start = time.perf_counter()
    try:
        finished = _run(jobs, args, start)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; {args.cache} keeps every job finished before it", file=sys.stderr)
        return 130
    problems = read(args.cache)
    print(report({name: problems[name] for name in names if name in problems}))
    return 0 if finished == len(jobs) else 1


def _run(jobs: list[Job], args: argparse.Namespace, start: float) -> int:
    """Every job into the cache as it finishes, one line each; how many finished."""
    from policies.limit.cache import store

    n = 0
    for n, entry in enumerate(run_jobs(jobs, args.workers, args.ray_address), 1):
        name = entry.pop("problem")
        store(args.cache, name, [entry])
        task = "reference" if entry["seed"] is None else entry["seed"]
        ratio = entry["episode_torque"] / entry["pinv_torque"]
        print(f"[{n}/{len(jobs)} {time.perf_counter() - start:6.0f} s] {name} {task}: {ratio:.4f} × pinv, "
              f"{entry['episode_torque'] / entry['optimal_torque']:.4f} × cache, success "
              f"{entry['replay']['success']}, {entry['status']}, {entry['cpu_time']:.1f} s CPU", flush=True)
    return n


if __name__ == "__main__":
    sys.exit(main())
