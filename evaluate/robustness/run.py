"""What the robustness board runs besides the scoreboard's episodes: the true plant's optima, the estimator's traces."""

from __future__ import annotations

import time
from typing import Any, Sequence

import numpy as np

from evaluate.robustness.settings import ESTIMATE_TIMES, PROG, entries, variants, with_zero_nominal

def solve_plant_optima(path: str, payloads: Sequence[float], seeds: Sequence[int], workers: int) -> int:
    """Fill the cache at ``path`` with the true plant's optimum of every task at every payload (solved on the
    twin of the loaded plant, ``policies.solve_optimal``; at 0 kg the shipped cache's entries); returns how
    many it solved."""
    from policies.optimal.cache import DEFAULT_CACHE, CachedProfile, load_cache, store_results, task_key_for
    from policies.optimal.solver import SolverConfig
    from policies.solve_optimal import chunks, run_jobs

    cache, shipped = load_cache(path), load_cache(DEFAULT_CACHE)
    solved = 0
    for payload in payloads:
        kwargs = {"payload_mass": float(payload)}
        missing = [s for s in seeds if task_key_for(s, **kwargs) not in cache]
        if payload == 0.0:
            store_results(path, [CachedProfile(**shipped[key]) for key in map(task_key_for, missing) if key in shipped])
            cache = load_cache(path)
            missing = [s for s in missing if task_key_for(s) not in cache]
        if not missing:
            continue
        print(f"{PROG}: solving the true plant's optimum of {len(missing)} tasks at {payload:g} kg", flush=True)
        for results in run_jobs(chunks(missing, -(-len(missing) // workers)), SolverConfig(), kwargs, workers, None):
            store_results(path, results)
            solved += len(results)
    return solved


# ------------------------------------------------------------------------- the estimator
def estimate_trace(payload: float, noise: float, seed: int) -> list[float]:
    """The payload estimate [kg] after every agent step of ``pinv`` on task ``seed`` (estimated model)."""
    from evaluate.rollout import make_env
    from policies import PseudoInverse

    env = make_env("random", payload_mass=payload, controller_model="estimated", velocity_noise=noise)
    policy = PseudoInverse()
    obs, _ = env.reset(seed=seed)
    policy.reset(env)
    trace = []
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(policy.predict(obs)[0])
        trace.append(float(info["payload_estimate"]))
        done = terminated or truncated
    env.close()
    return trace


def _traces(job: tuple[float, float, list[int]]) -> list[list[float]]:
    payload, noise, seeds = job
    return [estimate_trace(payload, noise, seed) for seed in seeds]


def estimator_errors(payloads: Sequence[float], noises: Sequence[float], seeds: Sequence[int], workers: int,
                     agent_dt: float = 0.1) -> list[dict[str, Any]]:
    """The estimate's relative error |m̂/m − 1| at :data:`ESTIMATE_TIMES` over the tasks: one row per
    (payload, noise) with the median, p90 and max [%] at each time."""
    jobs = [(p, n, list(seeds[i::workers])) for p in payloads if p > 0 for n in noises for i in range(workers)]
    if workers > 1:
        from concurrent.futures import ProcessPoolExecutor
        from multiprocessing import get_context

        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            parts = list(pool.map(_traces, jobs))
    else:
        parts = [_traces(job) for job in jobs]
    rows = []
    for payload in (p for p in payloads if p > 0):
        for noise in noises:
            traces = [t for job, part in zip(jobs, parts) if job[:2] == (payload, noise) for t in part]
            row: dict[str, Any] = {"payload_mass": payload, "velocity_noise": noise, "tasks": len(traces)}
            for t in ESTIMATE_TIMES:
                k = int(round(t / agent_dt)) - 1
                errors = [100.0 * abs(trace[min(k, len(trace) - 1)] / payload - 1.0) for trace in traces]
                row[f"{t:g}s"] = {"median": float(np.median(errors)), "p90": float(np.percentile(errors, 90)),
                                  "max": float(np.max(errors))}
            rows.append(row)
    return rows


def run_board(labels: Sequence[str], seeds: Sequence[int], payloads: Sequence[float], models: Sequence[str],
              noise: float, plant_cache: str, workers: int, progress: bool = True
              ) -> tuple[list[dict[str, Any]], list[dict[str, Any]], dict[str, Any]]:
    """Run the board: the true plant's optima where missing (``optimal-plant``), every policy in every env of
    :func:`variants`, then the estimator's errors. Returns (the episodes' rows, the estimator's rows, the
    timings and decision times for ``run_metadata.json``)."""
    from evaluate import scoreboard

    started = time.perf_counter()
    solved = solve_plant_optima(plant_cache, payloads, seeds, workers) if "optimal-plant" in labels else 0
    solve_seconds = time.perf_counter() - started
    rows = scoreboard.evaluate(entries(labels, plant_cache), {"random": list(seeds)}, workers=workers,
                               progress=progress, variants=variants(payloads, models, noise))
    decision_ms = scoreboard.decision_times(rows)
    rows = with_zero_nominal(rows, models)
    board_seconds = time.perf_counter() - started - solve_seconds
    noises = sorted({0.0, noise}) if "estimated" in models else []
    estimator = estimator_errors(payloads, noises, seeds, workers)
    return rows, estimator, {"solved_optima": solved, "solve_seconds": round(solve_seconds, 1),
                             "board_seconds": round(board_seconds, 1), "decision_ms": decision_ms}
