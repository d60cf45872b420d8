"""``python -m policies.limit``: a task's physical limit, solved (CasADi + IPOPT) and replayed in MuJoCo.

    python -m policies.limit --task reference --tube 0.045 --final 0.009 [--torque-limit 25] [--json OUT]

prints pinv's, the cache's (``optimal``) and the limit's ∫Σ|τᵢ|dt [N·m·s], each MuJoCo's, and their
ratios to pinv's, with the solve time and the replay's hand errors.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from envs.cli import DefaultsFormatter, OneLineParser, refuse, single_threaded

PROG = "python -m policies.limit"


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog=PROG, description=__doc__.split("\n\n")[0], formatter_class=DefaultsFormatter)
    p.add_argument("--task", default="reference", help="'reference', or random tasks' seeds, e.g. '0-4' "
                   "(validation 0-999)")
    p.add_argument("--tube", type=float, default=0.0, help="m, allowed hand distance from the reference (0: exact)")
    p.add_argument("--final", type=float, default=0.009, help="m, allowed final distance from the target")
    p.add_argument("--torque-limit", type=float, default=math.inf, help="N·m per joint (inf: none)")
    p.add_argument("--intervals", type=int, default=100, help="shooting intervals (divides the agent steps)")
    p.add_argument("--substeps", type=int, default=1, help="RK4 substeps per interval")
    p.add_argument("--max-iter", type=int, default=3000, help="IPOPT's iteration limit per solve")
    p.add_argument("--warm-starts", default="pinv,optimal", help="comma-separated policies that start IPOPT")
    p.add_argument("--allow-evaluation-seed", action="store_true",
                   help="solve an evaluation seed (1000-9999): for the final cache or solve times only")
    p.add_argument("--json", default=None, help="write the result as JSON to this path")
    return p


def _solve_one(env, seed, config) -> dict:
    """One task's limit, printed; its JSON entry."""
    from policies.limit.ocp import solve_task
    from policies.optimal.cache import task_key

    env.reset(seed=seed)
    options = env.unwrapped.replay_options()
    key = task_key(env)
    result = solve_task(env, options, config)
    r, s = result.replay, result.solution
    rows = [(name, torque) for name, torque in result.warm_torques.items()] + [("limit", r.episode_torque)]
    pinv = result.warm_torques.get("pinv")
    print(f"task {'reference' if seed is None else seed} ({key}): tube {config.tube} m, final {config.final} m, "
          f"torque limit {config.torque_limit} N·m, N={config.n_intervals}, substeps={config.substeps}")
    for name, torque in rows:
        ratio = f"  {torque / pinv:.4f} × pinv" if pinv else ""
        print(f"  {name:8s} {torque:10.3f} N·m·s{ratio}")
    print(f"  limit: IPOPT {s.status} from {s.warm_start}, {s.iterations} iterations, {s.solve_time:.1f} s wall, "
          f"{s.cpu_time:.1f} s CPU; MuJoCo replay: max error {r.max_error * 100:.3f} cm, final "
          f"{r.final_error * 100:.3f} cm, peak |τ| {r.peak_torque:.1f} N·m, success {r.success}; OCP objective "
          f"{s.objective:.3f} (replay − OCP: {result.drift:+.2e}), node-state drift {result.state_drift:.2e}")
    for name, t in result.tried.items():
        print(f"    from {name}: objective {t['objective']:.3f}, {t['status']}, {t['iterations']} it, "
              f"{t['solve_time']:.1f} s wall, {t['cpu_time']:.1f} s CPU")
    return {"task_key": key, "seed": seed, **result.summary(), "torques": s.torques.tolist(),
            "ratios": {name: torque / pinv for name, torque in rows} if pinv else {}}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    single_threaded()
    from envs.seeds import parse_seeds, require_not_evaluation
    from policies.limit.ocp import LimitConfig, config_dict

    seeds: list[int | None] = [None]
    if args.task != "reference":
        try:
            seeds = list(parse_seeds(args.task))
            if not seeds:
                raise ValueError(f"bad seed list {args.task!r}: no seed")
            if not args.allow_evaluation_seed:
                require_not_evaluation(seeds, "--task")
        except ValueError as err:
            return refuse(PROG, f"--task: {err} (or 'reference'; --allow-evaluation-seed for the final cache)")
    try:
        config = LimitConfig(tube=args.tube, final=args.final, torque_limit=args.torque_limit,
                             n_intervals=args.intervals, substeps=args.substeps, max_iter=args.max_iter,
                             warm_starts=tuple(w.strip() for w in args.warm_starts.split(",") if w.strip()))
    except ValueError as err:
        return refuse(PROG, str(err))

    import gymnasium as gym
    import numpy as np

    import envs  # noqa: F401

    env = gym.make("envs:SpaceManipulator-v0", task="reference" if seeds == [None] else "random")
    entries = []
    try:
        for seed in seeds:
            entries.append(_solve_one(env, seed, config))
            if args.json:  # after every task, so that a long batch keeps what it solved
                _write(args.json, config_dict(config), entries)
    except ValueError as err:
        return refuse(PROG, str(err))
    if len(entries) > 1:
        limit = [e["ratios"].get("limit", np.nan) for e in entries]
        cpu = [e["cpu_time"] for e in entries]
        print(f"{len(entries)} tasks: median limit {np.median(limit):.4f} × pinv, median CPU time "
              f"{np.median(cpu):.1f} s "
              f"(max {max(cpu):.1f} s), {sum(e['replay']['success'] for e in entries)} succeed in MuJoCo")
    return 0


def _write(path: str, config: dict, entries: list[dict]) -> None:
    """The JSON file: the options and every task's entry, keyed by ``policies.optimal.cache.task_key``."""
    with open(path, "w") as f:
        json.dump({"config": config, "tasks": {e["task_key"]: e for e in entries}}, f, indent=1)
        f.write("\n")


if __name__ == "__main__":
    sys.exit(main())
