"""Fill the optimal-control cache: ``python -m policies.solve_optimal``.

Solves the off-line null-space profile (``policies.optimal``) for the reference task
and random-task seeds, and stores each result by task key. Evaluation then replays the
cache instead of re-solving.

Examples::

    python -m policies.solve_optimal                       # reference + seeds 1000–1019
    python -m policies.solve_optimal --seeds 1000-1004 --budget 60
    python -m policies.solve_optimal --sweep 8,12,16,24    # basis-refinement study, reference task
"""

from __future__ import annotations

import argparse
import json
import sys

import gymnasium as gym
import numpy as np

import envs  # noqa: F401
from policies.optimal import DEFAULT_CACHE, ProfileOptimizer, load_cache, spline_basis, store_result, task_key


def parse_seeds(text: str) -> list[int]:
    """'1000-1019' or '1,2,5' → list of ints."""
    seeds: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        lo, _, hi = part.partition("-")
        seeds.extend(range(int(lo), int(hi) + 1) if hi else [int(lo)])
    return seeds


def solve_one(env: gym.Env, n_coef: int, budget: float, cache: str | None, force: bool) -> dict:
    key = task_key(env)
    cached = load_cache(cache).get(key) if cache and not force else None
    if cached is not None and cached["n_coef"] == n_coef:
        return cached
    result = ProfileOptimizer(env, n_coef=n_coef, time_budget=budget).solve()
    if cache:
        store_result(cache, result)
    row = result.__dict__.copy()
    row["final_improvement"] = result.final_improvement
    return row


def peak_null_speed(entry: dict, duration: float = 10.0, samples: int = 201) -> float:
    """Largest |s(t)| [rad/s] of a cached profile (its B-spline sampled on [0, duration])."""
    times = np.linspace(0.0, duration, samples)
    return float(np.max(np.abs(spline_basis(entry["n_coef"], duration, times) @ np.asarray(entry["coefficients"]))))


def report(cache_path: str) -> int:
    """One line per cached task plus medians: torque ratio, peak null speed, evaluations, seconds,
    last-iteration gain."""
    cache = load_cache(cache_path)
    if not cache:
        print(f"no cache at {cache_path}")
        return 1
    rows = []
    for key, entry in sorted(cache.items()):
        history = entry["history"]
        last_gain = (history[-2] - history[-1]) / abs(history[-2]) if len(history) > 1 else float("nan")
        peak = peak_null_speed(entry)
        rows.append((entry["episode_torque"] / entry["pinv_torque"], entry["evaluations"], entry["seconds"], last_gain,
                     peak))
        print(f"{key} ratio={rows[-1][0]:.3f} peak|s|={peak:.2f}rad/s evals={entry['evaluations']} "
              f"iters={entry['iterations']} {entry['seconds']:.0f}s last-iteration gain={last_gain:.2e} {entry['message']}")
    ratio, evals, secs, gain, peaks = (np.array(col, dtype=float) for col in zip(*rows))
    print(f"{len(rows)} tasks: median ratio {np.median(ratio):.3f}, peak null speed median {np.median(peaks):.2f} "
          f"(max {peaks.max():.2f}) rad/s, evaluations median {np.median(evals):.0f} "
          f"[{evals.min():.0f}–{evals.max():.0f}], seconds median {np.median(secs):.0f} (max {secs.max():.0f}), "
          f"last-iteration gain median {np.nanmedian(gain):.1e} (max {np.nanmax(gain):.1e}), "
          f"{sum(1 for e in cache.values() if e['message'].startswith('CONVERGENCE'))} converged")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m policies.solve_optimal", description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", default="1000-1019", help="random-task seeds, e.g. 1000-1019 or 3,5 ('' for none)")
    parser.add_argument("--no-reference", action="store_true", help="skip the reference task")
    parser.add_argument("--n-coef", type=int, default=12, help="B-spline coefficients (default 12)")
    parser.add_argument("--budget", type=float, default=150.0, help="seconds per task (default 150)")
    parser.add_argument("--cache", default=DEFAULT_CACHE, help="cache file (default: policies/pretrained/optimal_cache.json)")
    parser.add_argument("--force", action="store_true", help="re-solve tasks already in the cache")
    parser.add_argument("--report", action="store_true", help="print the cache's convergence summary and exit")
    parser.add_argument("--sweep", default="", help="comma-separated n_coef values to compare on the reference task (no caching)")
    args = parser.parse_args(argv)

    if args.report:
        return report(args.cache)
    if args.sweep:
        env = gym.make("SpaceManipulator-v0").unwrapped
        for n in [int(x) for x in args.sweep.split(",")]:
            env.reset()
            row = solve_one(env, n, args.budget, None, True)
            print(json.dumps({k: row[k] for k in ("n_coef", "episode_torque", "pinv_torque", "success", "evaluations",
                                                  "iterations", "seconds", "final_improvement", "message")}), flush=True)
        return 0

    jobs: list[tuple[str, int | None]] = [] if args.no_reference else [("reference", None)]
    jobs += [("random", s) for s in parse_seeds(args.seeds)]
    for task, seed in jobs:
        env = gym.make("SpaceManipulator-v0", task=task).unwrapped
        env.reset(seed=seed)
        row = solve_one(env, args.n_coef, args.budget, args.cache, args.force)
        print(f"{task:9s} seed={seed} torque={row['episode_torque']:.2f} pinv={row['pinv_torque']:.2f} "
              f"ratio={row['episode_torque'] / row['pinv_torque']:.3f} success={row['success']} "
              f"evals={row['evaluations']} iters={row['iterations']} {row['seconds']:.0f}s {row['message']}", flush=True)
        env.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
