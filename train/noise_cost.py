"""What exploration noise costs in torque: ``python -m train.noise_cost``.

Replays a task with white Gaussian noise on the null-space *speed* (one draw per agent
step, ramped by the env) and with the same noise on its *rate* (the
``NullAccelerationActionWrapper`` parametrization, step 0.03), added to an expert's action
(default pinv, the zero action), and prints the torque relative to the noise-free expert.
The measurement behind the training design.

Examples::

    python -m train.noise_cost                                   # reference task, pinv
    python -m train.noise_cost --expert rns --task-seeds 0-7 --sigmas 0.3 --rate-only
"""

from __future__ import annotations

import argparse
import sys

import gymnasium as gym
import numpy as np

import envs  # noqa: F401
from policies import make_policy
from policies.base import Policy, rollout
from policies.learned import integrate_null_speed
from policies.solve_optimal import parse_seeds


class NoisyNullSpeed(Policy):
    """An expert's action plus a fixed sequence of null speeds [rad/s] along n (one per agent step)."""

    name = "noisy"

    def __init__(self, expert: Policy, speeds: np.ndarray) -> None:
        super().__init__()
        self.expert = expert
        self.speeds = np.asarray(speeds, dtype=float)

    def reset(self, env: gym.Env) -> None:
        super().reset(env)
        self.expert.reset(env)

    def _action(self, observation: np.ndarray) -> np.ndarray:
        env = self._bound_env()
        k = min(env.step_count, len(self.speeds) - 1)
        return self.expert.predict(observation)[0] + self.speeds[k] * env.null_vector() / env.nu_max


def episode_torque(env: gym.Env, policy: Policy, options: dict) -> float:
    """``episode_torque`` [N·m·s] of one episode of ``policy`` on the task ``options``."""
    return float(rollout(env, policy, options)["episode_torque"])


def noise_speeds(n_steps: int, sigma: float, seed: int, on_rate: bool, step: float = 0.03) -> np.ndarray:
    """[n_steps] null speeds [env-action units]: white noise, or its integral through the null_accel integrator."""
    draws = np.random.default_rng(seed).normal(0.0, sigma, n_steps)
    if not on_rate:
        return draws
    speeds, s = [], 0.0
    for a in draws:
        s = integrate_null_speed(s, a, step)
        speeds.append(s)
    return np.array(speeds)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m train.noise_cost", description=__doc__.split("\n\n")[0])
    parser.add_argument("--sigmas", type=float, nargs="+", default=[0.01, 0.03, 0.1])
    parser.add_argument("--seeds", type=int, default=3, help="noise draws per setting")
    parser.add_argument("--expert", default="pinv", help="policy the noise is added to (default pinv)")
    parser.add_argument("--task-seeds", default="", help="random-task seeds, e.g. 0-7 (default: the reference task)")
    parser.add_argument("--rate-only", action="store_true", help="only the noise on the rate")
    args = parser.parse_args(argv)
    seeds = parse_seeds(args.task_seeds)
    if any(s >= 1000 for s in seeds):
        parser.error("--task-seeds must be below 1000 (1000+ are evaluation seeds)")
    env = gym.make("SpaceManipulator-v0", task="random" if seeds else "reference")
    expert = make_policy(args.expert)
    tasks = []
    for seed in seeds or [None]:
        env.reset(seed=seed)
        tasks.append((seed, {"q0": env.unwrapped.task.q0.copy(), "target": env.unwrapped.task.target.copy()}))
    n_steps = env.unwrapped.n_steps
    for seed, options in tasks:
        base = episode_torque(env, expert, options)
        label = "reference task" if seed is None else f"random task {seed}"
        print(f"{label}, no noise ({args.expert}): {base:.2f} N·m·s")
        for sigma in args.sigmas:
            def cost(on_rate: bool) -> float:
                return np.mean([episode_torque(env, NoisyNullSpeed(expert, noise_speeds(n_steps, sigma, s, on_rate)
                                                                   * env.unwrapped.nu_max), options)
                                for s in range(args.seeds)]) / base
            rate = cost(on_rate=True)
            if args.rate_only:
                print(f"σ = {sigma:<5g} noise on its rate (step 0.03): ×{rate:.3f}")
            else:
                print(f"σ = {sigma:<5g} noise on null speed: ×{cost(on_rate=False):.2f}   "
                      f"same noise on its rate (step 0.03): ×{rate:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
