"""What exploration noise costs in torque: ``python -m train.noise_cost``.

Replays the reference task with white Gaussian noise on the null-space *speed* (one draw
per agent step, ramped by the env) and with the same noise on its *rate* (the
``NullAccelerationActionWrapper`` parametrization, step 0.03), and prints the torque
relative to the noise-free pseudo-inverse. The measurement behind the training design.
"""

from __future__ import annotations

import argparse
import sys

import gymnasium as gym
import numpy as np

import envs  # noqa: F401
from policies.learned import integrate_null_speed
from policies.base import rollout
from policies.optimal import NullProfilePolicy


def noisy_torque(env: gym.Env, sigma: float, seed: int, on_rate: bool, step: float = 0.03) -> float:
    rng = np.random.default_rng(seed)
    draws = rng.normal(0.0, sigma, env.unwrapped.n_steps)
    if on_rate:
        speeds, s = [], 0.0
        for a in draws:
            s = integrate_null_speed(s, a, step)
            speeds.append(s)
        draws = np.array(speeds)
    return rollout(env, NullProfilePolicy(draws * env.unwrapped.nu_max), {})["episode_torque"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m train.noise_cost", description=__doc__.split("\n\n")[0])
    parser.add_argument("--sigmas", type=float, nargs="+", default=[0.01, 0.03, 0.1])
    parser.add_argument("--seeds", type=int, default=3, help="noise draws per setting")
    args = parser.parse_args(argv)
    env = gym.make("SpaceManipulator-v0")
    env.reset()
    base = rollout(env, NullProfilePolicy(np.zeros(env.unwrapped.n_steps)), {})["episode_torque"]
    print(f"reference task, no noise (pinv): {base:.2f} N·m·s")
    for sigma in args.sigmas:
        speed = np.mean([noisy_torque(env, sigma, s, on_rate=False) for s in range(args.seeds)]) / base
        rate = np.mean([noisy_torque(env, sigma, s, on_rate=True) for s in range(args.seeds)]) / base
        print(f"σ = {sigma:<5g} noise on null speed: ×{speed:.2f}   same noise on its rate (step 0.03): ×{rate:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
