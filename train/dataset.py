"""Training trajectories from a set of solved tasks: ``python -m train.dataset``.

Each solved task of a profile set (``policies.profile_set``: seed and optimal null-speed
B-spline) is replayed in the exact twin (``envs.twin``, the env's 5 ms tick), batched, and
recorded as (observation, action) pairs: the env's 31 observations at the start of every
agent step (``envs.kernel.record_profiles``) and the agent action of the ``null_speed`` mode
that the optimum applies there, a = s(t_{k+1}) / ν_max (env action a·n, as
``policies.optimal.NullProfilePolicy`` replays it in MuJoCo). A set solved in a ``path`` mode
(``--env-kwargs action_mode:path``, its coefficients interleaved per channel) gives the 35
observations and the agent's ``path``-mode action [s/ν_max, path action].

    python -m train.dataset --dataset train/data/optimal_profiles --out runs/trajectories.npz
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import asdict, dataclass
from typing import Sequence

import numpy as np

from envs import kernel, rules
from envs.cli import DefaultsFormatter, OneLineParser, parse_args, refuse, single_threaded
from envs.settings import EnvSettings
from envs.twin import Twin
from policies import profile_set
from policies.optimal import agent_step_basis
from policies.optimal.policy import plan_actions
from policies.optimal.solver import profiles as solver_profiles

PROG = "python -m train.dataset"


@dataclass
class Trajectories:
    """Replayed optima.

    Attributes:
        seed: [N] task seeds.
        observations: [N×T×31] float32, the env's observations at each agent step's start ([N×T×35] in the
            ``path`` modes).
        actions: [N×T] float32, the ``null_speed`` agent action there (s/ν_max); [N×T×C] in the ``path`` modes
            (:func:`agent_labels`).
        twin_torque: [N] the replay's torque in the twin [N·m·s].
        pinv_torque: [N] the zero action's MuJoCo torque (from the profile set) [N·m·s].
        success: [N] bool, the twin replay met the env's success conditions.
    """

    seed: np.ndarray
    observations: np.ndarray
    actions: np.ndarray
    twin_torque: np.ndarray
    pinv_torque: np.ndarray
    success: np.ndarray

    def save(self, path: str) -> None:
        np.savez_compressed(path, **asdict(self))

    @classmethod
    def load(cls, path: str) -> "Trajectories":
        with np.load(path) as data:
            return cls(**{name: data[name] for name in cls.__dataclass_fields__})


def set_twin(folder: str) -> Twin:
    """The exact twin of the settings a profile set was solved under (its ``meta.json``'s ``env_kwargs``)."""
    meta = profile_set.read_meta(folder) or {}
    return Twin(EnvSettings.from_kwargs({**meta.get("env_kwargs", {}), "task": "random"}))


def agent_labels(plans: np.ndarray, nu_max: float) -> np.ndarray:
    """The agent actions (float32) of plans: null speeds [...] rad/s → s/ν_max (the ``null_speed`` mode), or
    [... × C] in the ``path`` modes → [s/ν_max, the path action clipped to ±1] (the agent's ``path`` modes)."""
    plans = np.asarray(plans, dtype=float)
    if plans.ndim < 3:
        return (plans / nu_max).astype(np.float32)
    return np.concatenate([plans[..., :1] / nu_max, np.clip(plans[..., 1:], -1.0, 1.0)], -1).astype(np.float32)


def replay(profiles: profile_set.ProfileSet, twin: Twin | None = None) -> Trajectories:
    """Replay every profile of ``profiles`` in the exact twin (default: the env's default settings): in one
    compiled call for null-speed profiles, a batched agent-step loop for the ``path`` modes' profiles
    ([n_coef · C] coefficients, C = ``twin.channels``)."""
    twin = twin or Twin()
    channels = twin.channels
    basis = agent_step_basis(profiles.coefficients.shape[1] // channels, twin.settings)
    plans = solver_profiles(basis, profiles.coefficients, channels)  # [N × T] rad/s, or [N × T × C]
    tasks = twin.tasks_from_seeds([int(s) for s in profiles.seed])
    states = twin.reset(tasks)
    observations = np.zeros((len(tasks), twin.n_steps, twin.obs_size))
    if channels == 1:
        kernel.record_profiles(twin.chain, twin.loop, tasks, states, np.ascontiguousarray(plans), observations)
    else:
        for k in range(twin.n_steps):
            active = ~twin.done(states)
            observations[:, k], _ = twin.observe(states, tasks)
            null = observations[:, k, rules.OBS_NULL:rules.OBS_NULL + 3]
            twin.step(states, tasks, plan_actions(plans[:, k], null, twin.settings.nu_max, twin.action_size), active)
    out = twin.outcome(states)
    return Trajectories(seed=profiles.seed.copy(), observations=observations.astype(np.float32),
                        actions=agent_labels(plans, twin.settings.nu_max), twin_torque=out.torque,
                        pinv_torque=profiles.pinv_torque.copy(), success=out.success)


def main(argv: Sequence[str] | None = None) -> int:
    single_threaded()
    parser = OneLineParser(prog=PROG, description=__doc__.split("\n\n")[0], formatter_class=DefaultsFormatter)
    parser.add_argument("--dataset", default="train/data/optimal_profiles", help="a profile set folder")
    parser.add_argument("--out", required=True, help="output .npz of (observation, action) trajectories")
    parser.add_argument("--tasks", type=int, default=0, help="replay only the first N tasks (0: all)")
    args = parse_args(parser, argv)
    if isinstance(args, int):
        return args
    if args.tasks < 0:
        return refuse(PROG, "--tasks must be ≥ 0")
    out_folder = os.path.dirname(os.path.abspath(args.out))
    if not args.out.endswith(".npz") or not os.path.isdir(out_folder):  # before the replay, not after it
        return refuse(PROG, f"--out must be a .npz file in an existing folder, got {args.out!r}")
    try:
        profiles = profile_set.load(args.dataset)
    except (FileNotFoundError, ValueError) as err:
        return refuse(PROG, str(err))
    if args.tasks:
        profiles = profiles.select(slice(0, args.tasks))
    started = time.perf_counter()
    traj = replay(profiles, set_twin(args.dataset))
    traj.save(args.out)
    print(f"{len(traj.seed)} tasks × {traj.actions.shape[1]} steps to {args.out} in {time.perf_counter() - started:.0f} s; "
          f"twin replays successful {int(traj.success.sum())}/{len(traj.seed)}")
    return 0




if __name__ == "__main__":
    sys.exit(main())
