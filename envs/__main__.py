"""``python -m envs``: a physics report of ``SpaceManipulator-v0``.

Prints the compiled robot's parameters, the zero-action (pseudo-inverse) torque on the
reference task, and the worst momentum drift over episodes of random actions::

    python -m envs                 # reference task + 5 random tasks, seeded
    python -m envs --episodes 20
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from envs.space_manipulator import SpaceManipulatorEnv


def zero_action_episode(env: SpaceManipulatorEnv) -> dict:
    env.reset()
    while True:
        _, _, terminated, truncated, info = env.step(np.zeros(3))
        if terminated or truncated:
            return info


def worst_momentum_drift(env: SpaceManipulatorEnv, seed: int) -> tuple[float, float]:
    """Max over the episode of |P|/scale and |L|/scale under uniformly random actions."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    worst_p = worst_l = 0.0
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 3))
        P, L, scale = env.momentum()
        worst_p = max(worst_p, float(np.linalg.norm(P)) / scale)
        worst_l = max(worst_l, abs(L) / scale)
        done = terminated or truncated
    return worst_p, worst_l


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m envs", description="Physics report of SpaceManipulator-v0.",
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--episodes", type=int, default=5, help="random-action episodes for the momentum check")
    args = parser.parse_args(argv)
    env = SpaceManipulatorEnv()
    p = env.params
    print(f"masses [kg] {p.masses.tolist()}  Izz [kg m^2] {p.inertias_zz.tolist()}  "
          f"link lengths [m] {p.link_lengths.tolist()}  mount offset [m] {p.mount_offset}")
    print(f"MuJoCo step {env.model.opt.timestep * 1e3:g} ms (RK4), control tick {env.settings.control_dt * 1e3:g} ms, "
          f"agent step {env.settings.agent_dt * 1e3:g} ms")
    info = zero_action_episode(env)
    print(f"reference task, zero action (pinv): episode_torque {info['episode_torque']:.4f} N·m·s, "
          f"∫‖τ‖dt {info['episode_torque_l2']:.4f} N·m·s, final hand error {1e3 * info['final_hand_error']:.4f} mm, "
          f"max tracking error {1e3 * info['max_hand_error']:.4f} mm, base attitude change "
          f"{np.degrees(info['base_attitude_change']):.3f}°, success {info['success']}")
    random_env = SpaceManipulatorEnv(task="random")
    drifts = [worst_momentum_drift(env, 0)] + [worst_momentum_drift(random_env, s) for s in range(args.episodes)]
    worst = np.max(np.array(drifts), axis=0)
    print(f"momentum drift over {len(drifts)} random-action episodes (relative to gross momentum): "
          f"linear {worst[0]:.2e}, angular {worst[1]:.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
