"""The benchmark as a table of named measurements: each entry of :data:`MEASUREMENTS` times one thing
against its anchor and returns its rows (:class:`Figure`); :func:`run` runs them in order.

A measurement is a function of the run's :class:`Context`; it may leave raw numbers for the JSON's
``meta`` (``ctx.meta``) and values a later measurement reads as its anchor (``ctx.shared``).
"""

from __future__ import annotations

import os
import platform
from dataclasses import asdict, dataclass, field
from typing import Any, Callable

import gymnasium as gym
import mujoco
import numpy as np

from envs.seeds import EVALUATION_SEEDS, VALIDATION_SEEDS
from evaluate.benchmark.timing import (best_of, usable_cores, checked_decision_times, dme_latency,
                                       env_episode_seconds, mpc_decision_times, mpc_fresh_process,
                                       ppo_steps_per_second, ppo_twin_steps_per_second, raw_mujoco_seconds,
                                       reacher_steps_seconds, solver_fresh_process, solver_throughput,
                                       twin_task_latency, twin_vector_throughput, twin_vs_mujoco)
from policies.dme_expert import DMEExpert
from policies.mpc import MPCConfig

#: The goals, each stated once (the table's last column says whether it is met).
ENV_GOAL_OF_RAW = 0.75  # the env's agent steps/s as a fraction of raw mj_step's
DME_GOAL_US = 50.0  # the DME expert's time per action, caches cleared
TWIN_FORWARD_GOAL_MS = 1.0  # one task, 10 s episode, 5 ms tick
TWIN_GRADIENT_GOAL_MS = 10.0  # forward + gradient over 12 coefficients, 5 ms tick
TWIN_COARSE_GRADIENT_GOAL_MS = 1.0  # the same at the 50 ms tick
VECTOR_GOAL_STEPS = 100_000.0  # twin vector env, 256 rows, one core
TWIN_TORQUE_GOAL = 1e-3  # worst relative twin − MuJoCo episode_torque error
SOLVER_GOAL = 500.0  # tasks per minute on 2 cores, 8 restarts each, MuJoCo replays included
SOLVER_ONE_TASK_GOAL_S = 20.0  # one new task from a fresh process, compiling included
SOLVER_TEN_TASKS_GOAL_S = 60.0  # ten new tasks from a fresh process on 2 cores
MPC_FIRST_GOAL_MS = 1000.0  # mpc's first decision, without compiling
MPC_LATER_GOAL_MS = 20.0  # every later decision: median
MPC_LATER_P99_GOAL_MS = 100.0  # and p99
MPC_EPISODE_GOAL_S = 3.0  # a whole 10 s episode's computation (real-time factor above 3)
CHECK_GOAL_MS = 5.0  # ppo-checked's forward twin rollouts at the episode's start, in all


@dataclass
class Figure:
    """One row of the table: a measured value, its anchor and their ratio."""

    name: str
    value: float
    unit: str
    anchor_name: str = ""
    anchor_value: float = float("nan")
    ratio: float = float("nan")  # value / anchor (or anchor / value for "lower is better"; see ratio_label)
    ratio_label: str = ""
    goal: str = ""
    met: bool | None = None
    repeats: list[float] = field(default_factory=list)
    notes: str = ""


@dataclass
class Context:
    """What a measurement reads and leaves: the run's settings, the cores, ``meta`` (raw numbers for the
    JSON's ``meta``, by key) and ``shared`` (values later measurements use as anchors)."""

    quick: bool
    repeats: int
    log: Callable[[str], None]
    twin_envs: tuple[int, ...]
    twin_tasks: int
    solver_chunk: int
    start_cores: set[int] | None
    pinned: int | None
    meta: dict[str, Any] = field(default_factory=dict)
    shared: dict[str, Any] = field(default_factory=dict)

    def pin(self) -> None:
        """Back to the one pinned core."""
        if self.start_cores:
            os.sched_setaffinity(0, {self.pinned})

    def widen(self) -> None:
        """At most two of the starting cores, for parallel workers (spawned ones inherit it)."""
        if self.start_cores:
            os.sched_setaffinity(0, set(sorted(self.start_cores)[:2]))


@dataclass(frozen=True)
class Measurement:
    """One entry of the table: ``name`` (logged when it starts), its ``anchor`` and ``measure``, which returns
    its rows; ``solver`` entries run only with ``--solver``."""

    name: str
    anchor: str
    measure: Callable[[Context], list[Figure]]
    solver: bool = False


# ------------------------------------------------------------------------------ measurements
def env_throughput(ctx: Context) -> list[Figure]:
    """The env's agent steps/s (zero action, random actions, the DME expert) against raw ``mj_step``. One
    episode (10 simulated seconds) of each kind per round, interleaved, so that a burst of load elsewhere
    hits all of them alike."""
    env = gym.make("SpaceManipulator-v0")
    base = env.unwrapped
    expert = DMEExpert()
    rng = np.random.default_rng(0)
    s = base.settings
    env_episode_seconds(env, 1, expert)  # loads the compiled code
    times: dict[str, list[float]] = {"raw": [], "zero": [], "dme": [], "random": []}

    def per_episode(wall_and_steps: tuple[float, int]) -> float:  # wall time of n_steps agent steps [s]
        wall, steps = wall_and_steps
        return wall * base.n_steps / steps

    for _ in range(ctx.repeats):
        times["raw"].append(raw_mujoco_seconds(s.duration, s.agent_dt))
        times["zero"].append(per_episode(env_episode_seconds(env, 1)))
        times["dme"].append(per_episode(env_episode_seconds(env, 1, expert)))
        times["random"].append(per_episode(env_episode_seconds(env, 1, rng=rng)))
    env.close()
    best = {k: min(v) for k, v in times.items()}
    rate = {k: base.n_steps / v for k, v in best.items()}  # agent steps per wall second
    ctx.shared.update(env_rate=rate, env_times=times, n_ticks=base.n_ticks, n_substeps=base.n_substeps)
    figures = [Figure("raw mj_step (the physical limit)", rate["raw"], "agent steps/s", repeats=times["raw"],
                      notes=f"bundled MJCF, RK4 at {base.model.opt.timestep * 1e3:g} ms, constant ctrl; "
                            f"{base.n_ticks * base.n_substeps} mj_step per agent step")]
    for key, name in (("zero", "env, zero action"), ("random", "env, random actions"),
                      ("dme", "env, DME expert in the loop")):
        of_raw = rate[key] / rate["raw"]
        figures.append(Figure(name, rate[key], "agent steps/s", "raw mj_step", rate["raw"], of_raw, "of raw",
                              f"≥ {ENV_GOAL_OF_RAW:g} of raw", of_raw >= ENV_GOAL_OF_RAW, times[key]))
    return figures


def reacher(ctx: Context) -> list[Figure]:
    """The env's agent steps/s, random actions, against Gymnasium's Reacher-v5."""
    ours = ctx.shared["env_rate"]["random"]
    steps = 2000 if ctx.quick else 5000
    wall, _ = best_of(ctx.repeats, lambda: reacher_steps_seconds(steps))
    rate = steps / wall
    return [Figure("env agent steps/s, random actions", ours, "steps/s", "Reacher-v5, random actions",
                   rate, ours / rate, "of Reacher-v5", repeats=ctx.shared["env_times"]["random"],
                   notes=f"one agent step = {ctx.shared['n_ticks']} control ticks × "
                         f"{ctx.shared['n_substeps']} RK4 steps; Reacher-v5 = 2 Euler steps")]


def dme_expert_latency(ctx: Context) -> list[Figure]:
    """The DME expert's and the DME gradient's µs per action against the same ν with a finite-difference ∂G."""
    lat = ctx.meta["dme_latency_raw_s"] = dme_latency(500 if ctx.quick else 3000)
    us = {k: v * 1e6 for k, v in lat.items() if k != "fd_relative_difference"}
    fd = us["finite_difference"]
    return [Figure("DME expert, per action (caches cleared)", us["expert"], "µs", "same ν, finite-difference ∂G",
                   fd, fd / us["expert"], "× faster", f"≤ {DME_GOAL_US:g} µs", us["expert"] <= DME_GOAL_US,
                   notes=f"ν differs from the FD anchor by {lat['fd_relative_difference']:.1e} (relative)"),
            Figure("DME gradient, per action (caches cleared)", us["gradient"], "µs",
                   "same ν, finite-difference ∂G", fd, fd / us["gradient"], "× faster"),
            Figure("DME expert, per action in the env loop", us["expert_cached"], "µs",
                   "DME expert, caches cleared", us["expert"], us["expert"] / us["expert_cached"], "× faster",
                   notes="the observation already computed the state's DME sensitivity")]


def twin_one_task(ctx: Context) -> list[Figure]:
    """The twin's forward pass and forward + gradient on one task against their goals."""
    latency = ctx.meta["twin_task_latency_s"] = twin_task_latency(20 if ctx.quick else 50)
    ms = {k: 1e3 * v for k, v in latency.items()}
    figures = []
    for key, name, goal in (("exact_forward", "twin, one task, 10 s: forward at the 5 ms tick", TWIN_FORWARD_GOAL_MS),
                            ("exact_gradient", "twin, one task, 10 s: forward + gradient (12 coef.), 5 ms tick",
                             TWIN_GRADIENT_GOAL_MS),
                            ("coarse_gradient", "twin, one task, 10 s: forward + gradient (12 coef.), 50 ms tick",
                             TWIN_COARSE_GRADIENT_GOAL_MS)):
        figures.append(Figure(name, ms[key], "ms", "goal", goal, ms[key] / goal, "of goal", f"≤ {goal:g} ms",
                              ms[key] <= goal, notes="best of repeats; the reference task; exact forward-mode "
                                                     "derivatives through the closed loop" if "gradient" in key else
                                                     "best of repeats; the reference task"))
    return figures


def twin_accuracy(ctx: Context) -> list[Figure]:
    """The twin's worst relative episode-torque error against MuJoCo's, against its goal."""
    accuracy = ctx.meta["twin_vs_mujoco"] = twin_vs_mujoco(ctx.twin_tasks)
    return [Figure(f"twin vs MuJoCo, worst relative episode_torque error ({2 * ctx.twin_tasks} episodes)",
                   accuracy["worst"], "relative", "goal", TWIN_TORQUE_GOAL,
                   accuracy["worst"] / TWIN_TORQUE_GOAL, "of goal", f"≤ {TWIN_TORQUE_GOAL:g}",
                   accuracy["worst"] <= TWIN_TORQUE_GOAL and accuracy["success_agree"],
                   notes=f"validation seeds, zero action (worst {accuracy['worst_zero']:.1e}) and random "
                         f"12-coefficient profiles in ±0.3 rad/s (worst {accuracy['worst_random']:.1e}); mean "
                         f"{accuracy['mean']:.1e}; success flags agree: {accuracy['success_agree']}")]


def twin_vector(ctx: Context) -> list[Figure]:
    """The twin vector env's agent steps/s at each batch size against the MuJoCo env's."""
    results = ctx.meta["twin_vector"] = {}
    figures = []
    for num_envs in ctx.twin_envs:
        ctx.log(f"  {num_envs} envs ...")
        twin = results[num_envs] = twin_vector_throughput(num_envs, ctx.repeats, 10 if ctx.quick else 40)
        figures.append(Figure(f"twin vector env agent steps/s, {num_envs} envs (one core)", twin["twin"], "steps/s",
                              "MuJoCo env agent steps/s, random actions", twin["env"], twin["twin"] / twin["env"],
                              "× the MuJoCo env", f"≥ {VECTOR_GOAL_STEPS:,.0f}/s", twin["twin"] >= VECTOR_GOAL_STEPS,
                              twin["twin_times"], notes="random tasks and actions, SAME_STEP autoreset"))
    return figures


def mpc_decisions(ctx: Context) -> list[Figure]:
    """mpc's first decision, later decisions and computation per episode against their goals, and mpc-path's
    (the ``path`` mode) in the same run."""
    mpc = ctx.meta["mpc"] = mpc_decision_times(list(VALIDATION_SEEDS[100:103 if ctx.quick else 110]))
    return _mpc_figures("mpc", mpc, MPCConfig()) + mpc_path_decisions(ctx)


def mpc_path_decisions(ctx: Context) -> list[Figure]:
    """mpc-path's decisions (``action_mode="path"``) on the same tasks, against the same goals."""
    from policies.mpc import MPCPath

    mpc = ctx.meta["mpc_path"] = mpc_decision_times(list(VALIDATION_SEEDS[100:103 if ctx.quick else 110]),
                                                    "mpc-path")
    return _mpc_figures("mpc-path", mpc, MPCPath.DEFAULTS)


def _mpc_figures(name: str, mpc: dict[str, Any], config: MPCConfig) -> list[Figure]:
    """The three rows of one mpc's decision times."""
    rtf = 10.0 / (mpc["episode_median_ms"] / 1e3)
    to_pinv = "–" if mpc["median_to_pinv"] is None else f"{mpc['median_to_pinv']:.3f}"
    return [Figure(f"{name}, first decision (plans the maneuver, before the arm moves)", mpc["first_median_ms"],
                   "ms", "goal", MPC_FIRST_GOAL_MS, mpc["first_median_ms"] / MPC_FIRST_GOAL_MS, "of goal",
                   f"≤ {MPC_FIRST_GOAL_MS:g} ms", mpc["first_max_ms"] <= MPC_FIRST_GOAL_MS,
                   notes=f"median of {mpc['episodes']} validation tasks, max {mpc['first_max_ms']:.0f} ms; "
                         f"{config.first_restarts + 1} candidates (the network's plan, zero, rns, "
                         f"{config.first_restarts - 2} random), coarse then exact twin"),
            Figure(f"{name}, every later decision", mpc["later_median_ms"], "ms", "goal", MPC_LATER_GOAL_MS,
                   mpc["later_median_ms"] / MPC_LATER_GOAL_MS, "of goal",
                   f"median ≤ {MPC_LATER_GOAL_MS:g} ms, p99 ≤ {MPC_LATER_P99_GOAL_MS:g} ms",
                   mpc["later_median_ms"] <= MPC_LATER_GOAL_MS and mpc["later_p99_ms"] <= MPC_LATER_P99_GOAL_MS,
                   notes=f"p99 {mpc['later_p99_ms']:.1f} ms, max {mpc['later_max_ms']:.1f} ms; one re-plan per "
                         f"0.1 s agent step, K = {config.iterations} iterations on the "
                         f"{1e3 * config.control_dt:g} ms-tick twin"),
            Figure(f"{name}, computation per 10 s episode", mpc["episode_median_ms"] / 1e3, "s", "goal",
                   MPC_EPISODE_GOAL_S, mpc["episode_median_ms"] / 1e3 / MPC_EPISODE_GOAL_S, "of goal",
                   f"≤ {MPC_EPISODE_GOAL_S:g} s", mpc["episode_max_ms"] / 1e3 <= MPC_EPISODE_GOAL_S,
                   notes=f"real-time factor {rtf:.1f} (median), max {mpc['episode_max_ms'] / 1e3:.2f} s; median "
                         f"torque {to_pinv} × pinv on these tasks")]


def checked_check(ctx: Context) -> list[Figure]:
    """ppo-checked's check at the episode's start against its goal."""
    checked = checked_decision_times(list(VALIDATION_SEEDS[100:103 if ctx.quick else 130]))
    return [Figure("ppo-checked, the check at the episode's start", checked["median_ms"], "ms", "goal",
                   CHECK_GOAL_MS, checked["median_ms"] / CHECK_GOAL_MS, "of goal", f"≤ {CHECK_GOAL_MS:g} ms",
                   checked["median_ms"] <= CHECK_GOAL_MS,
                   notes=f"median of {checked['episodes']} validation tasks, p90 {checked['p90_ms']:.1f} ms, "
                         f"max {checked['max_ms']:.1f} ms; the network's rollout, rns's profile, "
                         f"{checked['ranked']} plans ranked on the 50 ms twin, {checked['exact']} scored exactly")]


def ppo_throughput(ctx: Context) -> list[Figure]:
    """PPO's env steps/s on the MuJoCo env (1 and 2 workers) and on the twin vector env, each against the
    env alone (2 workers: against 1)."""
    ctx.widen()  # parallel workers need cores
    steps = 1024 if ctx.quick else 4096
    ppo1 = ppo_steps_per_second(1, steps)
    ppo2 = ppo_steps_per_second(2, steps)
    cores = len(usable_cores() or [0]) if ctx.start_cores else os.cpu_count()
    ctx.pin()
    ppo_twin = ppo_twin_steps_per_second(256 * 16 * (2 if ctx.quick else 8))
    env_steps = ctx.shared["env_rate"]["zero"]
    twin = ctx.meta.get("twin_vector", {})
    vector = twin[ctx.twin_envs[0]]["twin"] if ctx.twin_envs else float("nan")
    return [Figure("PPO on the MuJoCo env, 1 worker (DummyVecEnv)", ppo1, "env steps/s",
                   "env alone, zero action", env_steps, ppo1 / env_steps, "of env",
                   notes="n_steps 128, batch 64, 2 epochs, MlpPolicy, CPU"),
            Figure("PPO on the MuJoCo env, 2 workers (SubprocVecEnv)", ppo2, "env steps/s", "PPO, 1 worker",
                   ppo1, ppo2 / ppo1, "× (speed-up)", notes=f"{cores} core(s) available to the workers"),
            Figure("PPO on the twin vector env, 256 envs (one core)", ppo_twin, "env steps/s",
                   "twin vector env alone", vector, ppo_twin / vector, "of the env",
                   notes="n_steps 16, batch 1024, 1 epoch, MlpPolicy (64×64), CPU: SB3's update sets the pace")]


def solver_rows(ctx: Context) -> list[Figure]:
    """The solver's tasks/min on 2 workers, one and ten new tasks from a fresh process, and mpc's first
    episode in a fresh process, against their goals (and a cold compile cache)."""
    chunk = ctx.solver_chunk
    ctx.widen()
    throughput = solver_throughput(chunk)
    first_seed = EVALUATION_SEEDS.stop - 20  # evaluation tasks no cache holds
    ctx.log("solver: one and ten new tasks from a fresh process (a warm and a cold compile cache) ...")
    one = solver_fresh_process(str(first_seed), 1)
    one_cold = solver_fresh_process(str(first_seed), 1, cold=True)
    ten = solver_fresh_process(f"{first_seed}-{first_seed + 9}", 2)
    ctx.log("mpc: one episode from a fresh process (a warm and a cold compile cache) ...")
    mpc_warm, mpc_cold = mpc_fresh_process(False), mpc_fresh_process(True)
    ctx.pin()
    ctx.meta["solver"] = {**throughput, "one_task_s": one, "one_task_cold_s": one_cold, "ten_tasks_s": ten,
                          "mpc_fresh_process_s": mpc_warm, "mpc_fresh_process_cold_s": mpc_cold}
    rate = throughput["tasks_per_min"]
    return [Figure("solver tasks/min, 2 workers (SolverConfig defaults: 8 restarts)", rate,
                   "tasks/min", "goal", SOLVER_GOAL, rate / SOLVER_GOAL, "of goal",
                   f"≥ {SOLVER_GOAL:g}/min", rate >= SOLVER_GOAL,
                   [t for times in throughput["times"] for t in times[1:]],
                   notes=f"MuJoCo pinv and replay measurements included; chunks of {chunk} after "
                         f"each worker's first; {throughput['successes']}/{throughput['tasks']} "
                         f"successful, median optimum/pinv {throughput['median_ratio']:.3f}"),
            Figure("solver, one new task from a fresh process", one, "s", "goal",
                   SOLVER_ONE_TASK_GOAL_S, one / SOLVER_ONE_TASK_GOAL_S, "of goal",
                   f"≤ {SOLVER_ONE_TASK_GOAL_S:g} s", one <= SOLVER_ONE_TASK_GOAL_S,
                   notes=f"python -m policies.solve_optimal --no-reference --seeds {first_seed}; with an "
                         f"empty compile cache (a machine's first run): {one_cold:.0f} s"),
            Figure("solver, ten new tasks from a fresh process, 2 workers", ten, "s", "goal",
                   SOLVER_TEN_TASKS_GOAL_S, ten / SOLVER_TEN_TASKS_GOAL_S, "of goal",
                   f"≤ {SOLVER_TEN_TASKS_GOAL_S:g} s", ten <= SOLVER_TEN_TASKS_GOAL_S,
                   notes=f"--seeds {first_seed}-{first_seed + 9} --workers 2 --chunk 5"),
            Figure("mpc, a fresh process's first episode (imports, network, compiled code loaded)",
                   mpc_warm, "s", "the same with an empty compile cache", mpc_cold, mpc_cold / mpc_warm,
                   "× (the first run's compiling)",
                   notes="the compiled kernels cache on disk (~/.cache/space-manipulator/numba): a "
                         "machine compiles once")]


#: The table, in the order it runs and prints; a new figure is one entry here.
MEASUREMENTS: tuple[Measurement, ...] = (
    Measurement("env throughput: raw mj_step, zero action, DME expert, random actions",
                "raw mj_step of the same MJCF at the same time step (the limit)", env_throughput),
    Measurement("Reacher-v5", "Gymnasium Reacher-v5, random actions", reacher),
    Measurement("DME expert latency", "the same ν with ∂G from central differences of the kernel's G",
                dme_expert_latency),
    Measurement("twin, one task", "the goals (1 ms, 10 ms; 1 ms at the 50 ms tick)", twin_one_task),
    Measurement("twin vs MuJoCo", "the goal, 1e-3 relative", twin_accuracy),
    Measurement("twin vector env", "the MuJoCo env's agent steps/s, random actions, same run", twin_vector),
    Measurement("mpc and mpc-path decision times",
                "the goals (1 s first, 20 ms median / 100 ms p99 later, 3 s an episode)",
                mpc_decisions),
    Measurement("ppo-checked's check", "the goal (5 ms)", checked_check),
    Measurement("PPO training throughput", "the env alone (1 worker; the twin); 1 worker (2 workers)",
                ppo_throughput),
    Measurement("solver: tasks/min on 2 workers, fresh processes", "the goals (500/min on 2 cores, 20 s, 60 s)",
                solver_rows, solver=True),
)

#: ``meta``'s measured entries, in the JSON's order (None where the measurement did not run).
META_KEYS = ("dme_latency_raw_s", "twin_task_latency_s", "twin_vs_mujoco", "solver", "twin_vector", "mpc",
             "mpc_path")


def run(quick: bool = False, solver: bool = False, log: Callable[[str], None] = print,
        twin_envs: tuple[int, ...] = (256,), twin_tasks: int = 20, solver_chunk: int = 128) -> dict[str, Any]:
    """Run :data:`MEASUREMENTS`; returns {"figures": [...], "meta": {...}} (JSON-ready).

    ``twin_envs``: batch sizes of the twin vector env rows; ``twin_tasks``: tasks of the twin-vs-MuJoCo
    row; ``solver``: also the solver rows (2 workers), ``solver_chunk`` tasks per chunk.
    """
    start_cores = usable_cores()
    pinned = min(start_cores) if start_cores else None
    ctx = Context(quick, 3 if quick else 8, log, twin_envs, twin_tasks, solver_chunk, start_cores, pinned)
    ctx.pin()
    figures: list[Figure] = []
    for measurement in MEASUREMENTS:
        if measurement.solver and not solver:
            continue
        log(f"{measurement.name} ...")
        figures.extend(measurement.measure(ctx))
    meta = {
        "python": platform.python_version(), "platform": platform.platform(), "processor": platform.processor(),
        "numpy": np.__version__, "mujoco": mujoco.__version__, "gymnasium": gym.__version__,
        "pinned_core": pinned, "cores_at_start": sorted(start_cores) if start_cores else None,
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "quick": quick, "repeats": ctx.repeats, **{key: ctx.meta.get(key) for key in META_KEYS},
    }
    if start_cores:
        os.sched_setaffinity(0, start_cores)
    return {"figures": [asdict(f) for f in figures], "meta": meta}
