"""Does MuJoCo's time step change the torque? The bundled MJCF against a copy at another step.

The computed-torque tick holds τ for ``control_dt`` (5 ms), so the MJCF step only decides
how finely RK4 integrates the held torque: 5 substeps of 1 ms or one of 5 ms. This study
runs the same policies on the same tasks with both models and prints the relative change
of ``episode_torque`` per policy (worst over the tasks), and the worst momentum drift
(|P| and |L| relative to the gross momentum, over every agent step) at either step::

    python -m studies.timestep_check                          # reference + validation seeds 0-24
    python -m studies.timestep_check --seeds 0-99 --other-timestep 0.0005

Tasks are the reference task and validation seeds only (never evaluation seeds).
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile

import numpy as np

from envs.settings import DEFAULT_XML
from envs.space_manipulator import SpaceManipulatorEnv
from envs.seeds import parse_seeds, require_not_evaluation
from policies import Policy, make_policy


class RandomNullActions(Policy):
    """Uniform random actions in [−1, 1]³, seeded per episode (the same draws for both models)."""

    name = "random"

    def __init__(self, seed: int) -> None:
        super().__init__()
        self.seed = seed
        self.rng = np.random.default_rng(seed)

    def reset(self, env) -> None:
        super().reset(env)
        self.rng = np.random.default_rng(self.seed)

    def _action(self, observation: np.ndarray) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, 3)


def model_at_timestep(timestep: float, folder: str) -> str:
    """A copy of the bundled MJCF at ``timestep`` [s]; its path."""
    text, n = re.subn(r'timestep="[^"]*"', f'timestep="{timestep!r}"', open(DEFAULT_XML).read(), count=1)
    if n != 1:
        raise RuntimeError(f"no timestep attribute in {DEFAULT_XML}")
    path = os.path.join(folder, f"space_manipulator_{timestep!r}.xml")
    with open(path, "w") as f:
        f.write(text)
    return path


def episode(env: SpaceManipulatorEnv, policy: Policy, seed: int | None) -> tuple[float, bool, float]:
    """(episode_torque [N·m·s], success, worst relative momentum drift) of one episode."""
    obs, _ = env.reset(seed=seed)
    policy.reset(env)
    drift = 0.0
    while True:
        obs, _, terminated, truncated, info = env.step(policy.predict(obs)[0])
        P, L, scale = env.momentum()
        drift = max(drift, float(np.linalg.norm(P)) / scale, abs(L) / scale)
        if terminated or truncated:
            return info["episode_torque"], bool(info["success"]), drift


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m studies.timestep_check", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--seeds", default="0-24", help="random-task seeds (validation range), besides the reference")
    parser.add_argument("--other-timestep", type=float, default=0.001, help="MJCF time step to compare with [s]")
    parser.add_argument("--policies", default="pinv,rns,dme,random", help="comma-separated; 'random' = random actions")
    args = parser.parse_args(argv)
    try:
        seeds = parse_seeds(args.seeds)
        require_not_evaluation(seeds, "--seeds")
    except ValueError as err:
        parser.exit(2, f"{parser.prog}: error: {err}\n")
    with tempfile.TemporaryDirectory() as folder:
        other_xml = model_at_timestep(args.other_timestep, folder)
        tasks = [("reference", None)] + [("random", s) for s in seeds]
        bundled = {t: SpaceManipulatorEnv(task=t) for t in ("reference", "random")}
        other = {t: SpaceManipulatorEnv(task=t, xml_file=other_xml) for t in ("reference", "random")}
        print(f"bundled MJCF step {bundled['reference'].model.opt.timestep} s against {args.other_timestep} s; "
              f"{len(tasks)} tasks (reference + seeds {args.seeds})")
        print(f"{'policy':8s} {'worst |Δτ|/τ':>13s} {'median':>10s}  worst task   τ(bundled)   τ(other)  success"
              f"       {'drift(bundled)':>14s} {'drift(other)':>12s}")
        for name in args.policies.split(","):
            changes, drifts = [], []
            for task, seed in tasks:
                policy = RandomNullActions(seed or 0) if name == "random" else make_policy(name)
                tau_b, ok_b, drift_b = episode(bundled[task], policy, seed)
                tau_o, ok_o, drift_o = episode(other[task], policy, seed)
                changes.append((abs(tau_b - tau_o) / tau_o, seed, tau_b, tau_o, ok_b == ok_o))
                drifts.append((drift_b, drift_o))
            worst = max(changes)
            label = "reference" if worst[1] is None else f"seed {worst[1]}"
            agree = sum(c[4] for c in changes)
            print(f"{name:8s} {worst[0]:13.2e} {np.median([c[0] for c in changes]):10.2e}  {label:10s} "
                  f"{worst[2]:11.6f} {worst[3]:10.6f}  same on {agree}/{len(changes)}"
                  f" {max(d[0] for d in drifts):14.1e} {max(d[1] for d in drifts):12.1e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
