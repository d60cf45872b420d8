"""``python -m policies.solve_optimal``: solve tasks' optimal null-speed profiles on the twin.

Two outputs, both measured by MuJoCo replays (``policies.optimal``):

* the **scoreboard cache** (default ``policies/pretrained/optimal_cache.json``): the
  reference task and evaluation seeds 1000–1099, replayed by the ``optimal`` policy;
* a **training set** (``--dataset DIR``, ``policies.profile_set``): thousands of tasks from
  seeds 10 000 up, the learned policy's training data.

Work is split into chunks of ``--chunk`` tasks (one batched solve each). Chunks run
in-process (``--workers N`` processes), or on a Ray cluster (``--ray-address auto`` or an
address; ``pip install -e ".[distributed]"``) with the same chunking, so both give identical
results. A training set is resumable: seeds it already holds are skipped, and any seed range
(``--seeds``) is a shard.

Examples::

    python -m policies.solve_optimal                                   # reference + seeds 1000–1099
    python -m policies.solve_optimal --dataset data/train_set --seeds 10000-15119 --workers 2
    python -m policies.solve_optimal --dataset data/train_set --seeds 10000-10999 --ray-address auto
    python -m policies.solve_optimal --report                          # the cache's summary
    python -m policies.solve_optimal --report --dataset data/train_set
    python -m policies.solve_optimal --dataset /tmp/short --seeds 10000-10003 --env-kwargs duration:2.0

``--env-kwargs`` changes the env's settings (a training set records them in ``meta.json``; a
cache entry's key covers them, so the scoreboard only finds entries of the default settings). With
``action_mode:path`` (or ``path_along``) the solver plans the null speed and the path action together
(``policies.optimal.solver``'s channels) and each task's coefficients are interleaved per channel
[n_coef · C], replayed in MuJoCo in that mode: the path-mode agent's training set
(``train/configs/ppo_path_clone.yml``)::

    python -m policies.solve_optimal --dataset train/data/path_profiles --seeds 10000-12047 \
        --env-kwargs action_mode:path --restarts 4 --coarse-evals 400 --fine-evals 20 --workers 2
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, Iterator, Sequence

import numpy as np

from envs.cli import DefaultsFormatter, KeyValueAction, OneLineParser, parse_args, refuse, single_threaded
from envs.seeds import (EVALUATION_SEEDS, SCOREBOARD_SEEDS, TRAINING_SEED_START, VALIDATION_SEEDS,
                        parse_seeds)
from envs.settings import PATH_AXES
from policies.optimal.cache import (
    DEFAULT_CACHE,
    CachedProfile,
    CacheError,
    load_cache,
    read_cache_file,
    store_results,
)
from policies.optimal.config import RESTART_KINDS, SolverConfig

PROG = "python -m policies.solve_optimal"
Job = list  # one chunk: task seeds (None = the reference task)


# ----------------------------------------------------------------------------- work
_SOLVERS: dict[Any, Any] = {}


def solve_chunk(seeds: Job, config: SolverConfig, env_kwargs: dict[str, Any]) -> list[CachedProfile]:
    """Solve one chunk on the twin and measure every profile in MuJoCo."""
    import gymnasium as gym

    import envs  # noqa: F401  (registers the env in worker processes)
    from envs.twin import Twin
    from policies.optimal import ProfileSolver, measure

    env_random = gym.make("envs:SpaceManipulator-v0", task="random", **env_kwargs).unwrapped
    env_reference = gym.make("envs:SpaceManipulator-v0", task="reference", **env_kwargs).unwrapped
    key = (config, json.dumps(env_kwargs, sort_keys=True))
    if key not in _SOLVERS:
        _SOLVERS[key] = ProfileSolver(Twin.from_env(env_random), config)
    solver = _SOLVERS[key]
    solutions = solver.solve(solver.fine.tasks_from_seeds(list(seeds)), task_seeds=list(seeds))
    results = []
    for seed, solution in zip(seeds, solutions):
        env = env_reference if seed is None else env_random
        env.reset(seed=seed)
        results.append(measure(env, solution, seed))
    env_random.close()
    env_reference.close()
    return results


def chunks(seeds: Sequence[int | None], size: int) -> list[Job]:
    return [list(seeds[i:i + size]) for i in range(0, len(seeds), size)]


def run_jobs(jobs: list[Job], config: SolverConfig, env_kwargs: dict[str, Any], workers: int,
             ray_address: str | None) -> Iterator[list[CachedProfile]]:
    """Each job's results as it finishes: sequentially, in a process pool, or on Ray."""
    args = (config, env_kwargs)
    if ray_address:
        try:
            import ray
        except ImportError:
            raise SystemExit(f'{PROG}: error: --ray-address needs Ray: pip install -e ".[distributed]"') from None
        ray.init(address=ray_address, ignore_reinit_error=True, log_to_driver=False)
        remote = ray.remote(num_cpus=1)(solve_chunk)
        pending = [remote.remote(job, *args) for job in jobs]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    elif workers > 1:
        import multiprocessing

        with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = [pool.submit(solve_chunk, job, *args) for job in jobs]
            for future in as_completed(futures):
                yield future.result()
    else:
        for job in jobs:
            yield solve_chunk(job, *args)


# --------------------------------------------------------------------------- report
def summary(results: Sequence[dict[str, Any]] | Any) -> dict[str, Any]:
    """Branch statistics of solved tasks: ratio to pinv, winning starts, base rotation."""
    ratio = np.array([r["episode_torque"] / r["pinv_torque"] for r in results])
    kinds = [r["restart_kind"] for r in results]
    base = np.degrees(np.abs([r["base_attitude_change"] for r in results]))
    twin_error = np.array([abs(r["twin_torque"] / r["episode_torque"] - 1) for r in results if r["success"]])
    twin_error = twin_error if len(twin_error) else np.full(1, np.nan)
    return {"tasks": len(ratio), "successes": int(sum(bool(r["success"]) for r in results)),
            "median_ratio": float(np.median(ratio)), "ratio_p10": float(np.percentile(ratio, 10)),
            "ratio_p90": float(np.percentile(ratio, 90)),
            "winners": {kind: kinds.count(kind) for kind in RESTART_KINDS if kind in kinds},
            "median_base_turn_deg": float(np.median(base)),
            "twin_vs_mujoco_max_rel": float(max(abs(r["twin_torque"] / r["episode_torque"] - 1) for r in results)),
            "twin_vs_mujoco_median_rel_successful": float(np.median(twin_error)),
            "twin_vs_mujoco_p99_rel_successful": float(np.percentile(twin_error, 99))}


def comparison(new: dict[str, dict[str, Any]], old: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The cache ``new`` against ``old`` on the tasks both hold: MuJoCo torque ratios new / old.

    Tasks are matched by seed (None for the reference task) where every entry of both caches has one, so
    that a cache keyed by another task-key format still compares; otherwise by task key.

    Raises:
        ValueError: no task matches, with the reason in one line.
    """
    if all("seed" in e for e in new.values()) and all("seed" in e for e in old.values()):
        by = "seed"
        new_by = {entry["seed"]: entry for entry in new.values()}
        old_by = {entry["seed"]: entry for entry in old.values()}
    else:
        by = "task key"
        new_by, old_by = new, old
    shared = sorted(set(new_by) & set(old_by), key=lambda s: (s is not None, str(s) if by == "task key" else s or 0))
    if not shared:
        without = "" if by == "seed" else " (the older cache has no seed fields, and no task key is in both)"
        raise ValueError(f"the two caches share no task by {by}{without}")
    if not all("episode_torque" in old_by[s] for s in shared):
        raise ValueError("the older cache's entries have no episode_torque to compare")
    ratio = np.array([new_by[s]["episode_torque"] / old_by[s]["episode_torque"] for s in shared])
    return {"tasks": len(shared), "matched_by": by, "median_ratio": float(np.median(ratio)),
            "min_ratio": float(ratio.min()), "max_ratio": float(ratio.max()), "worse": int((ratio > 1).sum()),
            "worse_than_0.1_percent": int((ratio > 1.001).sum()),
            "successes": int(sum(bool(new_by[s]["success"]) for s in shared))}


def report(cache: str, dataset: str | None, compare: str | None = None) -> int:
    if dataset:
        from policies import profile_set

        try:
            data = profile_set.load(dataset)
        except (FileNotFoundError, ValueError) as err:
            return refuse(PROG, str(err))
        rows = [{"episode_torque": t, "pinv_torque": p, "success": s, "restart_kind": k, "base_attitude_change": b,
                 "twin_torque": w} for t, p, s, k, b, w in zip(data.episode_torque, data.pinv_torque, data.success,
                                                               data.restart_kind, data.base_attitude_change,
                                                               data.twin_torque)]
        source = dataset
    else:
        try:
            entries = load_cache(cache)
        except CacheError as err:
            return refuse(PROG, str(err))
        rows = list(entries.values())
        source = cache
    if not rows:
        return refuse(PROG, f"no solved tasks in {source}")
    s = summary(rows)
    print(f"{source}: {s['tasks']} tasks, {s['successes']} successful; optimum / pinv median {s['median_ratio']:.3f} "
          f"(p10 {s['ratio_p10']:.3f}, p90 {s['ratio_p90']:.3f}); best start: "
          + ", ".join(f"{k} {v}" for k, v in s["winners"].items())
          + f"; median |base turn| {s['median_base_turn_deg']:.1f}°; twin vs MuJoCo torque within "
            f"{s['twin_vs_mujoco_max_rel']:.1e} (successful tasks: median {s['twin_vs_mujoco_median_rel_successful']:.1e}"
            f", p99 {s['twin_vs_mujoco_p99_rel_successful']:.1e})")
    if compare:
        if dataset:
            return refuse(PROG, "--compare compares two caches (not --dataset)")
        if not os.path.isfile(compare):
            return refuse(PROG, f"--compare: no cache at {compare}")
        try:
            c = comparison(entries, read_cache_file(compare))
        except (CacheError, ValueError) as err:
            return refuse(PROG, f"--compare {compare}: {err}")
        print(f"against {compare}: {c['tasks']} shared tasks (matched by {c['matched_by']}), torque ratio median {c['median_ratio']:.3f} "
              f"(min {c['min_ratio']:.3f}, max {c['max_ratio']:.3f}), {c['worse']} worse "
              f"({c['worse_than_0.1_percent']} by more than 0.1 %); {c['successes']}/{c['tasks']} replays successful")
    return 0


# ----------------------------------------------------------------------------- main
def check_env_kwargs(env_kwargs: dict[str, Any]) -> str | None:
    """Why ``env_kwargs`` cannot make the env (None if they can)."""
    from envs.settings import EnvSettings

    if "task" in env_kwargs:
        return "--env-kwargs must not set the task (random seeds, and the reference task for the cache)"
    try:
        EnvSettings.from_kwargs(env_kwargs)
    except ValueError as err:  # EnvSettings names and checks every setting
        return f"--env-kwargs: {err}"
    return None


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog=PROG, description=__doc__.split("\n\n")[0], formatter_class=DefaultsFormatter)
    p.add_argument("--seeds", default=None,
                   help="random-task seeds, e.g. 1000-1099 or 3,5 (default: 1000-1099 for the cache; required "
                        "with --dataset)")
    p.add_argument("--no-reference", action="store_true", help="skip the reference task (cache only)")
    p.add_argument("--cache", default=DEFAULT_CACHE, help="the scoreboard cache (JSON)")
    p.add_argument("--dataset", default=None, metavar="DIR",
                   help="write a profile set instead: training (seeds ≥ 10000) or validation (seeds 0–999) tasks")
    p.add_argument("--force", action="store_true", help="re-solve tasks already solved")
    p.add_argument("--chunk", type=int, default=128, help="tasks per batched solve")
    p.add_argument("--workers", type=int, default=1, help="in-process worker processes")
    p.add_argument("--ray-address", default=None, help="run the chunks on a Ray cluster ('auto' or ADDRESS)")
    p.add_argument("--env-kwargs", nargs="+", action=KeyValueAction, default={}, metavar="K:V",
                   help="SpaceManipulator-v0 settings, e.g. duration:2.0 (default: the env's defaults)")
    for field in dataclasses.fields(SolverConfig):
        if field.name in ("random_scales",):
            continue
        p.add_argument(f"--{field.name.replace('_', '-')}", type=type(field.default), default=field.default,
                       help=f"SolverConfig.{field.name}")
    p.add_argument("--report", action="store_true", help="print the summary of the cache (or --dataset) and exit")
    p.add_argument("--compare", metavar="CACHE", default=None,
                   help="with --report: the cache's MuJoCo torques against another cache's, on the tasks both hold")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    single_threaded()
    args = parse_args(build_parser(), argv)
    if isinstance(args, int):
        return args


    if args.report:
        return report(args.cache, args.dataset, args.compare)
    try:
        seeds = parse_seeds(args.seeds if args.seeds is not None else
                            ("" if args.dataset else f"{SCOREBOARD_SEEDS.start}-{SCOREBOARD_SEEDS.stop - 1}"))
        config = SolverConfig(**{f.name: getattr(args, f.name) for f in dataclasses.fields(SolverConfig)
                                 if f.name != "random_scales"})
    except ValueError as err:
        return refuse(PROG, str(err))
    if args.chunk < 1 or args.workers < 1:
        return refuse(PROG, "--chunk and --workers must be at least 1")
    env_kwargs = dict(args.env_kwargs)
    if env_kwargs:
        error = check_env_kwargs(env_kwargs)
        if error:
            return refuse(PROG, error)
    if env_kwargs.get("action_mode") in PATH_AXES and not args.dataset:
        return refuse(PROG, "the scoreboard cache holds the card mode's profiles (its keys leave the action mode out); "
                            "a path-mode solve writes a --dataset")
    if args.dataset:
        if not seeds:
            return refuse(PROG, "--dataset needs --seeds (training seeds from 10000 up, or validation seeds 0–999)")
        if any(s in EVALUATION_SEEDS for s in seeds):
            return refuse(PROG, f"a profile set takes training seeds (≥ {TRAINING_SEED_START}) or validation seeds "
                        f"({VALIDATION_SEEDS.start}–{VALIDATION_SEEDS.stop - 1}), never evaluation seeds")
        from policies import profile_set

        meta = {"solver": dataclasses.asdict(config), "env_kwargs": env_kwargs, "task": "random"}
        try:
            profile_set.write_meta(args.dataset, meta)
        except ValueError as err:
            return refuse(PROG, str(err))
        done = set() if args.force else profile_set.solved_seeds(args.dataset)
        todo: list[int | None] = [s for s in seeds if s not in done]
    else:
        if any(s not in EVALUATION_SEEDS for s in seeds):
            return refuse(PROG, "the scoreboard cache holds evaluation seeds (1000–9999); use --dataset for training seeds")
        from policies.optimal.cache import task_key_for

        try:
            cached = set() if args.force else set(load_cache(args.cache))
        except CacheError as err:
            return refuse(PROG, str(err))
        todo = [s for s in ([None] * (not args.no_reference) + seeds) if task_key_for(s, **env_kwargs) not in cached]
    print(f"{PROG}: {len(todo)} tasks to solve ({len(seeds) + (0 if args.dataset or args.no_reference else 1) - len(todo)} "
          f"already solved)", flush=True)
    if not todo:
        return 0
    workers = 1 if args.ray_address else args.workers
    jobs = chunks(todo, min(args.chunk, -(-len(todo) // workers)))  # every worker gets a share
    started = time.perf_counter()
    solved = 0
    try:
        for results in run_jobs(jobs, config, env_kwargs, args.workers, args.ray_address):
            if args.dataset:
                from policies import profile_set

                profile_set.write_part(args.dataset, profile_set.ProfileSet.from_results(results))
            else:
                store_results(args.cache, results)
            solved += len(results)
            elapsed = time.perf_counter() - started
            ratios = [r.ratio for r in results]
            print(f"{solved}/{len(todo)} tasks, {elapsed:.0f} s ({60 * solved / elapsed:.1f} tasks/min); chunk median "
                  f"optimum/pinv {np.median(ratios):.3f}, {sum(r.success for r in results)}/{len(results)} "
                  f"successful", flush=True)
    except KeyboardInterrupt:
        print(f"\n{PROG}: interrupted after {solved} tasks; finished chunks are saved, rerun to resume",
              file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
