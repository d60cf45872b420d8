"""Choose the analytic DME gains on *training* seeds: ``python -m policies.tune_dme``.

Grid search over the gains of :class:`DMEExpert`, :class:`DMEGradient` and
:class:`ReactionNullSpace` on random
tasks with seeds below 1000 (default 0–19; evaluation uses 1000–1019 and is never
looked at here). The score is the median over tasks of torque / pinv torque, counting a
failed episode as ratio ∞. Prints one line per setting and the best of each family.
"""

from __future__ import annotations

import argparse
import itertools
import sys

import gymnasium as gym
import numpy as np

import envs  # noqa: F401
from policies.dme_expert import DMEExpert, DMEGradient
from policies.base import rollout
from policies.pinv import PseudoInverse
from policies.reaction_null_space import ReactionNullSpace
from policies.solve_optimal import parse_seeds

EXPERT_GRID = {"gain": [0.01, 0.03, 0.1, 0.3], "h_damping": [0.05, 0.2, 0.5, 1.0]}
GRADIENT_GRID = {"gain": [0.01, 0.02, 0.05, 0.1, 0.2]}
RNS_GRID = {"gain": [0.5, 1.0], "damping": [0.05, 0.1, 0.2], "max_speed": [0.2, 0.4]}


def median_ratio(env: gym.Env, policy, seeds: list[int], baseline: dict[int, float]) -> tuple[float, float]:
    ratios = []
    for seed in seeds:
        env.reset(seed=seed)
        info = rollout(env, policy, {"q0": env.unwrapped.task.q0, "target": env.unwrapped.task.target})
        ratios.append(info["episode_torque"] / baseline[seed] if info["success"] else np.inf)
    return float(np.median(ratios)), float(np.mean(np.isfinite(ratios)))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m policies.tune_dme", description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", default="0-19", help="training seeds (must be < 1000)")
    parser.add_argument("--policies", nargs="+", default=["dme", "dme-gradient", "rns"], choices=["dme", "dme-gradient", "rns"])
    args = parser.parse_args(argv)
    seeds = parse_seeds(args.seeds)
    if any(s >= 1000 for s in seeds):
        parser.error("seeds ≥ 1000 are evaluation seeds; tune on seeds below 1000")
    env = gym.make("SpaceManipulator-v0", task="random")
    baseline = {}
    for seed in seeds:
        env.reset(seed=seed)
        baseline[seed] = rollout(env, PseudoInverse(), {"q0": env.unwrapped.task.q0,
                                                        "target": env.unwrapped.task.target})["episode_torque"]
    families = {"dme": (DMEExpert, EXPERT_GRID), "dme-gradient": (DMEGradient, GRADIENT_GRID),
                "rns": (ReactionNullSpace, RNS_GRID)}
    for cls, grid in (families[name] for name in args.policies):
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
