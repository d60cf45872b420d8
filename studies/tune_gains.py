"""Choose the gains of ``dme-gradient`` and ``rns`` on validation seeds: ``python -m studies.tune_gains``.

Grid search over the gains of :class:`policies.DMEGradient` and
:class:`policies.ReactionNullSpace` on random tasks with validation seeds (default 0–19;
evaluation seeds are refused). The score is the median over the tasks pinv solves of
torque / pinv torque, counting a failed episode as ratio ∞ (``envs.metrics``' ``"worst"`` rule).
Prints one line per setting and the best of each family. The DME law itself (``dme``, ``dme-hold``) is swept by
``python -m studies.dme_sweep``.
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys

import gymnasium as gym

import envs  # noqa: F401
from envs import metrics
from envs.seeds import VALIDATION_SEEDS, parse_seeds
from policies import DMEGradient, Policy, PseudoInverse, ReactionNullSpace
from policies.base import rollout

GRADIENT_GRID = {"gain": [0.01, 0.02, 0.05, 0.1, 0.2]}
RNS_GRID = {"gain": [0.5, 1.0], "damping": [0.05, 0.1, 0.2], "max_speed": [0.2, 0.4]}
FAMILIES = {"dme-gradient": (DMEGradient, GRADIENT_GRID), "rns": (ReactionNullSpace, RNS_GRID)}


def _task(env: gym.Env, seed: int) -> dict:
    env.reset(seed=seed)
    return {"q0": env.unwrapped.task.q0, "target": env.unwrapped.task.target}


def median_ratio(env: gym.Env, policy: Policy, seeds: list[int], baseline: dict[int, float]) -> tuple[float, float]:
    """(median over the tasks of ``seeds`` pinv solves (``baseline``: {seed: pinv's torque}) of τ/τ_pinv,
    success rate on them)."""
    solved = {}
    for seed in seeds:
        info = rollout(env, policy, _task(env, seed))
        if info["success"]:
            solved[seed] = info["episode_torque"]
    # failed="worst": the search picks gains, and a setting must not win by failing tasks.
    summary = metrics.summarize(metrics.task_ratios(solved, baseline, tasks=seeds, failed="worst"))
    return (math.nan, math.nan) if summary.median is None else (summary.median, summary.solved / summary.tasks)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m studies.tune_gains", description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", default="0-19", help="validation seeds, 0–999 (default 0-19)")
    parser.add_argument("--policies", nargs="+", default=list(FAMILIES), choices=list(FAMILIES))
    args = parser.parse_args(argv)
    try:
        seeds = parse_seeds(args.seeds)
    except ValueError as err:
        parser.error(str(err))
    if not seeds or any(s not in VALIDATION_SEEDS for s in seeds):
        parser.error(f"--seeds must be validation seeds {VALIDATION_SEEDS.start}–{VALIDATION_SEEDS.stop - 1}")
    env = gym.make("SpaceManipulator-v0", task="random")
    baseline = {}
    for seed in seeds:
        info = rollout(env, PseudoInverse(), _task(env, seed))
        if info["success"]:
            baseline[seed] = info["episode_torque"]
    for cls, grid in (FAMILIES[name] for name in args.policies):
        best = None
        for values in itertools.product(*grid.values()):
            kwargs = dict(zip(grid.keys(), values))
            score, success = median_ratio(env, cls(**kwargs), seeds, baseline)
            print(f"{cls.name:13s} {kwargs} median ratio {score:.4f} success {success:.2f}", flush=True)
            if best is None or score < best[0]:
                best = (score, kwargs)
        print(f"BEST {cls.name}: {best[1]} median ratio {best[0]:.4f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
