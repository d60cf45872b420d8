"""Throughput and latency benchmarks, each figure a ratio against an anchor measured in the same run.

    python -m evaluate.benchmark                        # a few minutes
    python -m evaluate.benchmark --quick                # fewer repeats (seconds per figure)
    python -m evaluate.benchmark --solver               # adds the solver's rows on 2 workers (about 2 min)
    python -m evaluate.benchmark --solver --json results/benchmark.json   # the committed figures

Everything runs in one process pinned to one core (``os.sched_setaffinity``, where the platform
has it) with one BLAS/OpenMP thread, so figures from different runs compare. On a shared machine
absolute numbers still move with the load; the ratios move less, since numerator and anchor see
the same machine a few seconds apart: throughputs are the best of several interleaved repeats (the
least disturbed one), latencies the median of many single calls.

| Figure                                  | Anchor                                                      |
|-----------------------------------------|-------------------------------------------------------------|
| env agent steps/s, zero / DME / random  | raw ``mj_step`` of the same MJCF at the same time step (the limit) |
| env agent steps/s, random               | also Gymnasium ``Reacher-v5``, random actions               |
| DME expert µs per action                | the same ν with ∂G from central differences of the kernel's G |
| twin, one task: forward, forward + gradient | the goal (1 ms, 10 ms; 1 ms at the 50 ms tick)         |
| twin vector env agent steps/s           | the MuJoCo env's agent steps/s, random actions, same run    |
| twin vs MuJoCo, episode torque          | the goal, 1e-3 relative                                     |
| PPO env steps/s, MuJoCo 1 / 2 workers, twin | the env alone (1 worker); 1 worker (2 workers)          |
| solver: one task and 10 tasks from a fresh process, tasks/min | the goals (20 s, 60 s, 500/min on 2 cores) |

The PPO and solver figures need more than one core to show a speed-up: for them (only) the
affinity is widened to at most two of the cores the process started with.
"""

from __future__ import annotations

import os

# Before numpy / torch load: one thread each, so one core means one core.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("MUJOCO_GL", "osmesa")

import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import asdict, dataclass, field  # noqa: E402
from typing import Any, Callable  # noqa: E402

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import envs  # noqa: E402,F401  (registers SpaceManipulator-v0)
from envs import dme, kernel  # noqa: E402
from envs.settings import DEFAULT_XML  # noqa: E402
from envs.space_manipulator import SpaceManipulatorEnv  # noqa: E402
from envs.seeds import EVALUATION_SEEDS, TRAINING_SEED_START, VALIDATION_SEEDS  # noqa: E402
from policies import compiled as policies_compiled  # noqa: E402
from policies.dme_expert import DMEExpert, DMEGradient  # noqa: E402
from policies.mpc import MPCConfig  # noqa: E402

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


def _best_of(repeats: int, run: Callable[[], float]) -> tuple[float, list[float]]:
    """Smallest wall time [s] over ``repeats`` calls of ``run`` (each returns its own wall time)."""
    times = [run() for _ in range(repeats)]
    return min(times), times


# ------------------------------------------------------------------------------------ physics
def raw_mujoco_seconds(sim_seconds: float, agent_dt: float = 0.1) -> float:
    """Wall time [s] of plain ``mj_step`` over ``sim_seconds`` of the bundled MJCF, constant ctrl."""
    model = mujoco.MjModel.from_xml_path(DEFAULT_XML)
    data = mujoco.MjData(model)
    n_agent = int(round(agent_dt / model.opt.timestep))  # one agent step of MuJoCo steps per call
    calls = int(round(sim_seconds / agent_dt))
    data.qpos[3:] = np.deg2rad([15.0, -45.0, -20.0])
    data.ctrl[:] = [0.5, -0.3, 0.2]  # N·m, mild: the arm keeps a plausible speed for 10 s
    start = time.perf_counter()
    for i in range(calls):
        if i % 100 == 0:  # back to rest every 10 simulated seconds, like an episode
            data.qvel[:] = 0.0
        mujoco.mj_step(model, data, nstep=n_agent)
    return time.perf_counter() - start


def env_episode_seconds(env: gym.Env, episodes: int, policy: Any = None, rng: np.random.Generator | None = None
                        ) -> tuple[float, int]:
    """Wall time [s] and agent steps of ``episodes`` episodes (zero, random or policy actions)."""
    steps = 0
    start = time.perf_counter()
    for _ in range(episodes):
        obs, _ = env.reset()
        if policy is not None:
            policy.reset(env)
        while True:
            if policy is not None:
                action, _ = policy.predict(obs)
            elif rng is not None:
                action = rng.uniform(-1.0, 1.0, 3).astype(np.float32)
            else:
                action = np.zeros(3, dtype=np.float32)
            obs, _, terminated, truncated, _ = env.step(action)
            steps += 1
            if terminated or truncated:
                break
    return time.perf_counter() - start, steps


def reacher_steps_seconds(steps: int) -> float:
    """Wall time [s] of ``steps`` random-action steps of Gymnasium's Reacher-v5."""
    env = gym.make("Reacher-v5")
    env.reset(seed=0)
    env.action_space.seed(0)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    wall = time.perf_counter() - start
    env.close()
    return wall


# --------------------------------------------------------------------------------- DME expert
def _at_fixed_state(steps: int = 10) -> tuple[SpaceManipulatorEnv, np.ndarray]:
    """A reference-task env advanced ``steps`` zero-action steps (the arm moving), and its obs."""
    env = SpaceManipulatorEnv()
    obs, _ = env.reset()
    for _ in range(steps):
        obs, *_ = env.step(np.zeros(3))
    return env, obs


def per_call_seconds(calls: int, fn: Callable[[], Any]) -> float:
    """Median wall time [s] of one ``fn()`` over ``calls`` calls, timed one by one."""
    samples = np.empty(calls)
    clock = time.perf_counter
    for i in range(calls):
        t0 = clock()
        fn()
        samples[i] = clock() - t0
    return float(np.median(samples))


def finite_difference_dme(env: SpaceManipulatorEnv, gap_damping: float, h: float = 1e-6) -> np.ndarray:
    """``envs.kernel.dme_sensitivity``'s output at the env's state with ∂G_b/∂q̃ from central differences
    of the kernel's G (eq. 7) at q ± h [rad] instead of the analytic derivatives (the anchor)."""
    qpos, qvel = env.data.qpos, env.data.qvel
    T = np.zeros(kernel.T_SIZE)
    kernel.terms(env.controller_model, *qpos[3:6].tolist(), *qvel[3:6].tolist(), T, True)
    E = np.zeros(kernel.E_SIZE)
    kernel.dme_sensitivity(T, float(qpos[2]), gap_damping, E)
    for j in range(3):
        G = []
        for sign in (1.0, -1.0):
            q = qpos[3:6].copy()
            q[j] += sign * h
            Tj, Ej = np.zeros(kernel.T_SIZE), np.zeros(kernel.E_SIZE)
            kernel.terms(env.controller_model, *q.tolist(), *qvel[3:6].tolist(), Tj, True)
            kernel.dme_sensitivity(Tj, float(qpos[2]), gap_damping, Ej)
            G.append(Ej[kernel.E_G:kernel.E_G + 3].copy())
        E[kernel.E_DG + 3 * (j + 1):kernel.E_DG + 3 * (j + 2)] = (G[0] - G[1]) / (2 * h)
    alpha_b = dme.wrap_axis(E[kernel.E_ALPHA] - qpos[2])
    lam = E[kernel.E_LAM_MIN], E[kernel.E_LAM_MAX]
    a0 = dme.axis_rate(alpha_b, *lam, *E[kernel.E_DG:kernel.E_DG + 3], gap_damping)
    for j in range(3):
        dG = E[kernel.E_DG + 3 * (j + 1):kernel.E_DG + 3 * (j + 2)]
        E[kernel.E_H + j] = dme.axis_rate(alpha_b, *lam, *dG, gap_damping) + a0 * T[kernel.T_F + j]
    return E


def dme_latency(calls: int) -> dict[str, float]:
    """Seconds per action of the DME policies, all per-state caches cleared before each call."""
    env, obs = _at_fixed_state()
    expert, gradient = DMEExpert(), DMEGradient()
    expert.reset(env)
    gradient.reset(env)
    out: dict[str, float] = {}

    def fresh(policy: Any) -> Callable[[], Any]:
        def call() -> Any:
            env.invalidate_caches()  # time the real work, not the per-state cache
            return policy.predict(obs)
        return call

    out["expert"] = per_call_seconds(calls, fresh(expert))
    out["gradient"] = per_call_seconds(calls, fresh(gradient))
    out["expert_cached"] = per_call_seconds(calls, lambda: expert.predict(obs))  # as in the env loop: obs did the work
    out["sensitivity"] = per_call_seconds(calls, lambda: (env.invalidate_caches(), env.kernel_dme()))

    # The anchor: the same law on the same state, its sensitivity from finite differences.
    vdx, vdy = env.desired_hand_velocity().tolist()
    ux, uy = env.motion_direction()
    nu = np.empty(3)

    def fd_expert() -> np.ndarray:
        E = finite_difference_dme(env, expert.gap_damping)
        policies_compiled.dme_null_velocity(env.kernel_terms(), E, float(env.data.qpos[2]), vdx, vdy, ux, uy,
                                            expert.gain, expert.h_damping, nu)
        return nu / env.settings.nu_max

    out["finite_difference"] = per_call_seconds(max(calls // 4, 50), lambda: (env.invalidate_caches(), fd_expert()))
    env.invalidate_caches()
    analytic = expert.null_velocity()
    fd = fd_expert() * env.settings.nu_max
    out["fd_relative_difference"] = float(np.linalg.norm(fd - analytic) / max(np.linalg.norm(analytic), 1e-300))
    env.close()
    return out


# ----------------------------------------------------------------------------------- training
def _usable_cores() -> set[int] | None:
    return set(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None


def ppo_steps_per_second(n_envs: int, total_steps: int) -> float:
    """SB3 PPO environment steps per wall second (DummyVecEnv for 1, SubprocVecEnv above)."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    vec_cls = DummyVecEnv if n_envs == 1 else SubprocVecEnv
    venv = make_vec_env("envs:SpaceManipulator-v0", n_envs=n_envs, seed=0, vec_env_cls=vec_cls)
    n_steps = 128
    model = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=64, n_epochs=2, device="cpu", seed=0, verbose=0)
    model.set_logger(Logger(folder=None, output_formats=[]))  # SB3's default makes an SB3-* folder in /tmp
    model.learn(total_timesteps=n_envs * n_steps)  # warm-up: workers started, torch kernels loaded
    start = time.perf_counter()
    model.learn(total_timesteps=total_steps, reset_num_timesteps=False)
    wall = time.perf_counter() - start
    venv.close()
    return total_steps / wall


# ------------------------------------------------------------------------- twin and solver
def twin_vs_mujoco(n_tasks: int, n_coef: int = 12, scale: float = 0.3) -> dict[str, Any]:
    """Relative |twin − MuJoCo| of ``episode_torque`` on ``n_tasks`` validation tasks (spread over seeds
    0–999), each with the zero action and a random ``n_coef``-coefficient null-speed B-spline (uniform in
    ±``scale`` rad/s): one batched twin rollout of all 2·n_tasks episodes, and their MuJoCo replays
    (``NullProfilePolicy``). Also whether every success flag agrees, and both sides' wall times [s]."""
    from envs.twin import Twin
    from policies.optimal import agent_step_basis, replay

    seeds = list(VALIDATION_SEEDS[::max(1, len(VALIDATION_SEEDS) // n_tasks)][:n_tasks])
    env = gym.make("envs:SpaceManipulator-v0", task="random").unwrapped
    twin = Twin.from_env(env)
    rng = np.random.default_rng(0)
    coefficients = np.vstack([np.zeros((n_tasks, n_coef)), rng.uniform(-scale, scale, (n_tasks, n_coef))])
    speeds = coefficients @ agent_step_basis(n_coef, twin.settings).T
    t0 = time.perf_counter()
    out = twin.rollout(twin.tasks_from_seeds(seeds + seeds), speeds)
    twin_s = time.perf_counter() - t0
    infos = []
    t0 = time.perf_counter()
    for seed, c in zip(seeds + seeds, coefficients):
        env.reset(seed=seed)
        infos.append(replay(env, c))
    mujoco_s = time.perf_counter() - t0
    env.close()
    rel = np.abs(out.torque / np.array([i["episode_torque"] for i in infos]) - 1)
    return {"worst": float(rel.max()), "mean": float(rel.mean()), "worst_zero": float(rel[:n_tasks].max()),
            "worst_random": float(rel[n_tasks:].max()), "tasks": n_tasks, "seeds": seeds,
            "success_agree": bool((out.success == [i["success"] for i in infos]).all()),
            "successes": int(out.success.sum()), "twin_s": twin_s, "mujoco_s": mujoco_s}


def twin_task_latency(repeats: int) -> dict[str, float]:
    """Best wall times [s] of one task's 10 s episode on the twin: forward at the 5 ms tick, and forward plus
    the exact gradient over 12 B-spline coefficients at the 5 ms and at the 50 ms tick (the solver's and
    ``mpc``'s objective, ``envs.kernel.profile_objective``), on the reference task."""
    from envs.twin import Twin
    from policies.optimal import ProfileSolver, SolverConfig

    out: dict[str, float] = {}
    coefficients = np.random.default_rng(0).uniform(-0.3, 0.3, (1, 12))
    for tick, label in ((0.005, "exact"), (0.05, "coarse")):
        solver = ProfileSolver(Twin().with_tick(tick), SolverConfig(coarse_control_dt=tick))
        tasks = solver.fine.tasks_from_seeds([None])
        for grad in (False, True):
            solver.objective(solver.fine, tasks, coefficients, grad=grad)  # loads the compiled code
            times = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                solver.objective(solver.fine, tasks, coefficients, grad=grad)
                times.append(time.perf_counter() - t0)
            out[f"{label}_{'gradient' if grad else 'forward'}"] = min(times)
    return out


def _solver_worker(seed_chunks: list[list[int]]) -> dict[str, Any]:
    """In one worker process: ``solve_chunk`` (``SolverConfig`` defaults, MuJoCo replays included) on each
    chunk in turn; each chunk's wall time [s] and results."""
    from policies.optimal import SolverConfig
    from policies.solve_optimal import solve_chunk

    times, results = [], []
    for seeds in seed_chunks:
        t0 = time.perf_counter()
        results.extend(solve_chunk(seeds, SolverConfig(), {}))
        times.append(time.perf_counter() - t0)
    return {"pid": os.getpid(), "times": times, "successes": sum(r.success for r in results),
            "ratios": [r.ratio for r in results], "tasks": len(results)}


def solver_throughput(chunk: int, workers: int = 2, chunks_per_worker: int = 2,
                      first_seed: int = TRAINING_SEED_START + 900_000) -> dict[str, Any]:
    """Tasks per minute of ``python -m policies.solve_optimal``'s work on ``workers`` spawned processes
    running at once, each solving ``chunks_per_worker`` chunks of ``chunk`` training tasks in turn. The
    rate counts the chunks after each worker's first (which loads the compiled code): the sum over
    workers of tasks / wall time."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    if chunks_per_worker < 2:
        raise ValueError("chunks_per_worker must be at least 2: the first one loads the compiled code")
    jobs = [[list(range(first_seed + (w * chunks_per_worker + k) * chunk,
                        first_seed + (w * chunks_per_worker + k + 1) * chunk)) for k in range(chunks_per_worker)]
            for w in range(workers)]
    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        done = [f.result() for f in [pool.submit(_solver_worker, job) for job in jobs]]
    if len({d["pid"] for d in done}) != workers:
        raise RuntimeError("the workers did not run in separate processes; the rate would be wrong")
    rate = 60.0 * sum(chunk * (len(d["times"]) - 1) / sum(d["times"][1:]) for d in done)
    ratios = [r for d in done for r in d["ratios"]]
    return {"tasks_per_min": rate, "times": [d["times"] for d in done], "tasks": sum(d["tasks"] for d in done),
            "successes": sum(d["successes"] for d in done), "median_ratio": float(np.median(ratios)),
            "chunk": chunk, "workers": workers}


def solver_fresh_process(seeds: str, workers: int, cold: bool = False) -> float:
    """Wall time [s] of ``python -m policies.solve_optimal --no-reference --seeds SEEDS`` in a fresh process
    (new evaluation tasks into a scratch cache), as a user runs it; with ``cold``, numba's cache is an
    empty folder, so the process compiles everything first (the first run on a machine)."""
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as scratch:
        env = dict(os.environ)
        if cold:
            env["NUMBA_CACHE_DIR"] = os.path.join(scratch, "numba")
        argv = [sys.executable, "-m", "policies.solve_optimal", "--no-reference", "--seeds", seeds, "--workers",
                str(workers), "--chunk", "5", "--cache", os.path.join(scratch, "cache.json")]
        t0 = time.perf_counter()
        subprocess.run(argv, env=env, check=True, capture_output=True, text=True, timeout=1800)
        return time.perf_counter() - t0


def mpc_decision_times(seeds: list[int]) -> dict[str, float]:
    """``mpc`` (its defaults) in MuJoCo on ``seeds``: ms per decision (the episodes' first decisions, and every
    later one), ms of computation per 10 s episode, and the episodes' median torque ratio to pinv."""
    from evaluate.rollout import run_episode
    from policies import PseudoInverse, make_policy

    env = gym.make("SpaceManipulator-v0", task="random")
    mpc = make_policy("mpc")
    run_episode(mpc, env, seed=seeds[0])  # loads the compiled code and the network
    first, later, totals, ratios = [], [], [], []
    for seed in seeds:
        done = len(mpc.decision_seconds)
        info = run_episode(mpc, env, seed=seed).info
        pinv = run_episode(PseudoInverse(), env, seed=seed).info
        times = 1e3 * np.array(mpc.decision_seconds[done:])
        first.append(times[0])
        later.extend(times[1:])
        totals.append(times.sum())
        ratios.append(info["episode_torque"] / pinv["episode_torque"])
    env.close()
    return {"first_median_ms": float(np.median(first)), "first_max_ms": float(np.max(first)),
            "later_median_ms": float(np.median(later)), "later_p99_ms": float(np.percentile(later, 99)),
            "later_max_ms": float(np.max(later)), "episode_median_ms": float(np.median(totals)),
            "episode_max_ms": float(np.max(totals)), "median_to_pinv": float(np.median(ratios)), "episodes": len(seeds)}


def checked_decision_times(seeds: list[int]) -> dict[str, float]:
    """``ppo-checked``'s check (its defaults) at the start of episodes on ``seeds``: ms per check."""
    from policies import make_policy

    env = gym.make("SpaceManipulator-v0", task="random")
    checked = make_policy("ppo-checked")
    env.reset(seed=seeds[0])
    checked.reset(env)  # loads the compiled code
    times = []
    for seed in seeds:
        env.reset(seed=seed)
        checked.reset(env)
        times.append(1e3 * checked.decision_seconds[-1])
    env.close()
    heads = checked.heads.heads if checked.heads is not None else 0
    return {"median_ms": float(np.median(times)), "p90_ms": float(np.percentile(times, 90)),
            "max_ms": float(np.max(times)), "episodes": len(seeds), "ranked": heads + 2 if heads else 0,
            "exact": checked.exact_heads if heads else 2}


def mpc_fresh_process(cold: bool) -> float:
    """Wall time [s] of a fresh process that builds ``mpc`` and runs one episode (imports included), with
    numba's compile cache as it is, or (``cold``) empty: the compile cost of a machine's first run."""
    import subprocess
    import tempfile

    code = ("import gymnasium as gym, envs; from policies import make_policy; from evaluate.rollout import "
            "run_episode; run_episode(make_policy('mpc'), gym.make('SpaceManipulator-v0', task='random'), seed=3)")
    with tempfile.TemporaryDirectory() as scratch:
        env = dict(os.environ)
        if cold:
            env["NUMBA_CACHE_DIR"] = os.path.join(scratch, "numba")
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True, timeout=1800)
        return time.perf_counter() - t0


# ------------------------------------------------------------------------------ twin vector env
def twin_vector_throughput(num_envs: int, repeats: int, vector_steps: int) -> dict[str, Any]:
    """Agent steps/s of the twin vector env and of the MuJoCo env, interleaved.

    Both run random tasks with uniform random actions in [−1, 1]³. The twin vector env
    (``envs.twin_vector.TwinVectorEnv``, ``num_envs`` sub-envs, SAME_STEP autoreset, so every step is
    ``num_envs`` agent steps) runs ``vector_steps`` steps per repeat; the MuJoCo env one episode.
    Returns the best rates [agent steps/s] of ``repeats`` rounds and each round's wall times [s].
    """
    from envs.twin_vector import TwinVectorEnv

    venv = TwinVectorEnv(num_envs, task="random", autoreset_mode="SameStep")
    rng = np.random.default_rng(0)
    venv.reset(seed=TRAINING_SEED_START)
    venv.step(np.zeros((num_envs, 3), dtype=np.float32))  # loads the compiled code
    env = gym.make("SpaceManipulator-v0", task="random")
    env.reset(seed=TRAINING_SEED_START)
    twin_times, env_times, env_rates = [], [], []
    for _ in range(repeats):
        actions = rng.uniform(-1.0, 1.0, (vector_steps, num_envs, 3)).astype(np.float32)
        t0 = time.perf_counter()
        for action in actions:
            venv.step(action)
        twin_times.append(time.perf_counter() - t0)
        wall, steps = env_episode_seconds(env, 1, rng=rng)
        env_times.append(wall)
        env_rates.append(steps / wall)
    env.close()
    venv.close()
    return {"twin": vector_steps * num_envs / min(twin_times), "env": max(env_rates), "twin_times": twin_times,
            "env_times": env_times}


def ppo_twin_steps_per_second(total_steps: int, num_envs: int = 256) -> float:
    """SB3 PPO environment steps per wall second on the twin vector env (``vec_env: twin``): the update's
    cost against the env's, with a 64×64 MLP and one epoch per 256×16 rollout."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger

    from policies.action_modes import ActionSpec
    from train.twin_vec_env import TwinVecEnv

    venv = TwinVecEnv(num_envs, ActionSpec(action_mode="null_speed"), task="random")
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=1024, n_epochs=1, device="cpu", seed=0, verbose=0)
    model.set_logger(Logger(folder=None, output_formats=[]))
    model.learn(total_timesteps=num_envs * 16)  # warm-up
    start = time.perf_counter()
    model.learn(total_timesteps=total_steps, reset_num_timesteps=False)
    wall = time.perf_counter() - start
    venv.close()
    return total_steps / wall


# ------------------------------------------------------------------------------------- driver
def run(quick: bool = False, solver: bool = False, log: Callable[[str], None] = print,
        twin_envs: tuple[int, ...] = (256,), twin_tasks: int = 20, solver_chunk: int = 128) -> dict[str, Any]:
    """Measure everything; returns {"figures": [...], "meta": {...}} (JSON-ready).

    ``twin_envs``: batch sizes of the twin vector env rows; ``twin_tasks``: tasks of the twin-vs-MuJoCo
    row; ``solver``: also the solver rows (2 workers), ``solver_chunk`` tasks per chunk.
    """
    start_cores = _usable_cores()
    pinned = None
    if start_cores:
        pinned = min(start_cores)
        os.sched_setaffinity(0, {pinned})
    repeats = 3 if quick else 8
    figures: list[Figure] = []

    # Env throughput against raw MuJoCo. One episode (10 simulated seconds) of each kind per
    # round, interleaved, so that a burst of load elsewhere hits all of them alike.
    log("env throughput: raw mj_step, zero action, DME expert, random actions ...")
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

    for _ in range(repeats):
        times["raw"].append(raw_mujoco_seconds(s.duration, s.agent_dt))
        times["zero"].append(per_episode(env_episode_seconds(env, 1)))
        times["dme"].append(per_episode(env_episode_seconds(env, 1, expert)))
        times["random"].append(per_episode(env_episode_seconds(env, 1, rng=rng)))
    env.close()
    best = {k: min(v) for k, v in times.items()}
    rate = {k: base.n_steps / v for k, v in best.items()}  # agent steps per wall second
    figures.append(Figure("raw mj_step (the physical limit)", rate["raw"], "agent steps/s", repeats=times["raw"],
                          notes=f"bundled MJCF, RK4 at {base.model.opt.timestep * 1e3:g} ms, constant ctrl; "
                                f"{base.n_ticks * base.n_substeps} mj_step per agent step"))
    for key, name in (("zero", "env, zero action"), ("random", "env, random actions"),
                      ("dme", "env, DME expert in the loop")):
        of_raw = rate[key] / rate["raw"]
        figures.append(Figure(name, rate[key], "agent steps/s", "raw mj_step", rate["raw"], of_raw, "of raw",
                              f"≥ {ENV_GOAL_OF_RAW:g} of raw", of_raw >= ENV_GOAL_OF_RAW, times[key]))

    log("Reacher-v5 ...")
    ours = rate["random"]
    reacher_steps = 2000 if quick else 5000
    reacher_wall, _ = _best_of(repeats, lambda: reacher_steps_seconds(reacher_steps))
    reacher = reacher_steps / reacher_wall
    figures.append(Figure("env agent steps/s, random actions", ours, "steps/s", "Reacher-v5, random actions",
                          reacher, ours / reacher, "of Reacher-v5", repeats=times["random"],
                          notes=f"one agent step = {base.n_ticks} control ticks × "
                                f"{base.n_substeps} RK4 steps; Reacher-v5 = 2 Euler steps"))

    log("DME expert latency ...")
    lat = dme_latency(500 if quick else 3000)
    us = {k: v * 1e6 for k, v in lat.items() if k != "fd_relative_difference"}
    figures.append(Figure("DME expert, per action (caches cleared)", us["expert"], "µs", "same ν, finite-difference ∂G",
                          us["finite_difference"], us["finite_difference"] / us["expert"], "× faster",
                          f"≤ {DME_GOAL_US:g} µs", us["expert"] <= DME_GOAL_US,
                          notes=f"ν differs from the FD anchor by {lat['fd_relative_difference']:.1e} (relative)"))
    figures.append(Figure("DME gradient, per action (caches cleared)", us["gradient"], "µs",
                          "same ν, finite-difference ∂G", us["finite_difference"],
                          us["finite_difference"] / us["gradient"], "× faster"))
    figures.append(Figure("DME expert, per action in the env loop", us["expert_cached"], "µs",
                          "DME expert, caches cleared", us["expert"], us["expert"] / us["expert_cached"], "× faster",
                          notes="the observation already computed the state's DME sensitivity"))

    log("twin, one task ...")
    latency = twin_task_latency(20 if quick else 50)
    ms = {k: 1e3 * v for k, v in latency.items()}
    for key, name, goal in (("exact_forward", "twin, one task, 10 s: forward at the 5 ms tick", TWIN_FORWARD_GOAL_MS),
                            ("exact_gradient", "twin, one task, 10 s: forward + gradient (12 coef.), 5 ms tick",
                             TWIN_GRADIENT_GOAL_MS),
                            ("coarse_gradient", "twin, one task, 10 s: forward + gradient (12 coef.), 50 ms tick",
                             TWIN_COARSE_GRADIENT_GOAL_MS)):
        figures.append(Figure(name, ms[key], "ms", "goal", goal, ms[key] / goal, "of goal", f"≤ {goal:g} ms",
                              ms[key] <= goal, notes="best of repeats; the reference task; exact forward-mode "
                                                     "derivatives through the closed loop" if "gradient" in key else
                                                     "best of repeats; the reference task"))

    log(f"twin vs MuJoCo, {twin_tasks} tasks × (zero, random profile) ...")
    accuracy = twin_vs_mujoco(twin_tasks)
    figures.append(Figure(f"twin vs MuJoCo, worst relative episode_torque error ({2 * twin_tasks} episodes)",
                          accuracy["worst"], "relative", "goal", TWIN_TORQUE_GOAL,
                          accuracy["worst"] / TWIN_TORQUE_GOAL, "of goal", f"≤ {TWIN_TORQUE_GOAL:g}",
                          accuracy["worst"] <= TWIN_TORQUE_GOAL and accuracy["success_agree"],
                          notes=f"validation seeds, zero action (worst {accuracy['worst_zero']:.1e}) and random "
                                f"12-coefficient profiles in ±0.3 rad/s (worst {accuracy['worst_random']:.1e}); mean "
                                f"{accuracy['mean']:.1e}; success flags agree: {accuracy['success_agree']}"))

    twin_results = {}
    for num_envs in twin_envs:
        log(f"twin vector env, {num_envs} envs ...")
        twin = twin_results[num_envs] = twin_vector_throughput(num_envs, repeats, 10 if quick else 40)
        figures.append(Figure(f"twin vector env agent steps/s, {num_envs} envs (one core)", twin["twin"], "steps/s",
                              "MuJoCo env agent steps/s, random actions", twin["env"], twin["twin"] / twin["env"],
                              "× the MuJoCo env", f"≥ {VECTOR_GOAL_STEPS:,.0f}/s", twin["twin"] >= VECTOR_GOAL_STEPS,
                              twin["twin_times"], notes="random tasks and actions, SAME_STEP autoreset"))

    log("mpc decision times ...")
    mpc = mpc_decision_times(list(VALIDATION_SEEDS[100:103 if quick else 110]))
    figures.append(Figure("mpc, first decision (plans the maneuver, before the arm moves)", mpc["first_median_ms"],
                          "ms", "goal", MPC_FIRST_GOAL_MS, mpc["first_median_ms"] / MPC_FIRST_GOAL_MS, "of goal",
                          f"≤ {MPC_FIRST_GOAL_MS:g} ms", mpc["first_max_ms"] <= MPC_FIRST_GOAL_MS,
                          notes=f"median of {mpc['episodes']} validation tasks, max {mpc['first_max_ms']:.0f} ms; "
                                f"{MPCConfig().first_restarts + 1} candidates (the network's plan, zero, rns, "
                                f"{MPCConfig().first_restarts - 2} random), coarse then exact twin"))
    figures.append(Figure("mpc, every later decision", mpc["later_median_ms"], "ms", "goal", MPC_LATER_GOAL_MS,
                          mpc["later_median_ms"] / MPC_LATER_GOAL_MS, "of goal",
                          f"median ≤ {MPC_LATER_GOAL_MS:g} ms, p99 ≤ {MPC_LATER_P99_GOAL_MS:g} ms",
                          mpc["later_median_ms"] <= MPC_LATER_GOAL_MS and mpc["later_p99_ms"] <= MPC_LATER_P99_GOAL_MS,
                          notes=f"p99 {mpc['later_p99_ms']:.1f} ms, max {mpc['later_max_ms']:.1f} ms; one re-plan per "
                                f"0.1 s agent step, K = {MPCConfig().iterations} iterations on the exact twin"))
    rtf = 10.0 / (mpc["episode_median_ms"] / 1e3)
    figures.append(Figure("mpc, computation per 10 s episode", mpc["episode_median_ms"] / 1e3, "s", "goal",
                          MPC_EPISODE_GOAL_S, mpc["episode_median_ms"] / 1e3 / MPC_EPISODE_GOAL_S, "of goal",
                          f"≤ {MPC_EPISODE_GOAL_S:g} s", mpc["episode_max_ms"] / 1e3 <= MPC_EPISODE_GOAL_S,
                          notes=f"real-time factor {rtf:.1f} (median), max {mpc['episode_max_ms'] / 1e3:.2f} s; median "
                                f"torque {mpc['median_to_pinv']:.3f} × pinv on these tasks"))

    log("ppo-checked's check ...")
    checked = checked_decision_times(list(VALIDATION_SEEDS[100:103 if quick else 130]))
    figures.append(Figure("ppo-checked, the check at the episode's start", checked["median_ms"], "ms", "goal",
                          CHECK_GOAL_MS, checked["median_ms"] / CHECK_GOAL_MS, "of goal", f"≤ {CHECK_GOAL_MS:g} ms",
                          checked["median_ms"] <= CHECK_GOAL_MS,
                          notes=f"median of {checked['episodes']} validation tasks, p90 {checked['p90_ms']:.1f} ms, "
                                f"max {checked['max_ms']:.1f} ms; the network's rollout, rns's profile, "
                                f"{checked['ranked']} plans ranked on the 50 ms twin, {checked['exact']} scored exactly"))

    log("PPO training throughput ...")
    if start_cores:
        os.sched_setaffinity(0, set(sorted(start_cores)[:2]))  # parallel workers need cores
    ppo_steps = 1024 if quick else 4096
    ppo1 = ppo_steps_per_second(1, ppo_steps)
    ppo2 = ppo_steps_per_second(2, ppo_steps)
    cores = len(_usable_cores() or [0]) if start_cores else os.cpu_count()
    if start_cores:
        os.sched_setaffinity(0, {pinned})
    ppo_twin = ppo_twin_steps_per_second(256 * 16 * (2 if quick else 8))
    env_steps = rate["zero"]
    figures.append(Figure("PPO on the MuJoCo env, 1 worker (DummyVecEnv)", ppo1, "env steps/s",
                          "env alone, zero action", env_steps, ppo1 / env_steps, "of env",
                          notes="n_steps 128, batch 64, 2 epochs, MlpPolicy, CPU"))
    figures.append(Figure("PPO on the MuJoCo env, 2 workers (SubprocVecEnv)", ppo2, "env steps/s", "PPO, 1 worker",
                          ppo1, ppo2 / ppo1, "× (speed-up)", notes=f"{cores} core(s) available to the workers"))
    vector = twin_results[twin_envs[0]]["twin"] if twin_envs else float("nan")
    figures.append(Figure("PPO on the twin vector env, 256 envs (one core)", ppo_twin, "env steps/s",
                          "twin vector env alone", vector, ppo_twin / vector, "of the env",
                          notes="n_steps 16, batch 1024, 1 epoch, MlpPolicy (64×64), CPU: SB3's update sets the pace"))

    solver_meta = None
    if solver:
        log(f"solver: tasks/min on 2 workers × 2 chunks of {solver_chunk} tasks ...")
        if start_cores:
            os.sched_setaffinity(0, set(sorted(start_cores)[:2]))  # the spawned workers inherit it
        throughput = solver_throughput(solver_chunk)
        first_seed = EVALUATION_SEEDS.stop - 20  # evaluation tasks no cache holds
        log("solver: one and ten new tasks from a fresh process (a warm and a cold compile cache) ...")
        one = solver_fresh_process(str(first_seed), 1)
        one_cold = solver_fresh_process(str(first_seed), 1, cold=True)
        ten = solver_fresh_process(f"{first_seed}-{first_seed + 9}", 2)
        log("mpc: one episode from a fresh process (a warm and a cold compile cache) ...")
        mpc_warm, mpc_cold = mpc_fresh_process(False), mpc_fresh_process(True)
        if start_cores:
            os.sched_setaffinity(0, {pinned})
        solver_meta = {**throughput, "one_task_s": one, "one_task_cold_s": one_cold, "ten_tasks_s": ten,
                       "mpc_fresh_process_s": mpc_warm, "mpc_fresh_process_cold_s": mpc_cold}
        rate_min = throughput["tasks_per_min"]
        figures.append(Figure("solver tasks/min, 2 workers (SolverConfig defaults: 8 restarts)", rate_min,
                              "tasks/min", "goal", SOLVER_GOAL, rate_min / SOLVER_GOAL, "of goal",
                              f"≥ {SOLVER_GOAL:g}/min", rate_min >= SOLVER_GOAL,
                              [t for times in throughput["times"] for t in times[1:]],
                              notes=f"MuJoCo pinv and replay measurements included; chunks of {solver_chunk} after "
                                    f"each worker's first; {throughput['successes']}/{throughput['tasks']} "
                                    f"successful, median optimum/pinv {throughput['median_ratio']:.3f}"))
        figures.append(Figure("solver, one new task from a fresh process", one, "s", "goal",
                              SOLVER_ONE_TASK_GOAL_S, one / SOLVER_ONE_TASK_GOAL_S, "of goal",
                              f"≤ {SOLVER_ONE_TASK_GOAL_S:g} s", one <= SOLVER_ONE_TASK_GOAL_S,
                              notes=f"python -m policies.solve_optimal --no-reference --seeds {first_seed}; with an "
                                    f"empty compile cache (a machine's first run): {one_cold:.0f} s"))
        figures.append(Figure("solver, ten new tasks from a fresh process, 2 workers", ten, "s", "goal",
                              SOLVER_TEN_TASKS_GOAL_S, ten / SOLVER_TEN_TASKS_GOAL_S, "of goal",
                              f"≤ {SOLVER_TEN_TASKS_GOAL_S:g} s", ten <= SOLVER_TEN_TASKS_GOAL_S,
                              notes=f"--seeds {first_seed}-{first_seed + 9} --workers 2 --chunk 5"))
        figures.append(Figure("mpc, a fresh process's first episode (imports, network, compiled code loaded)",
                              mpc_warm, "s", "the same with an empty compile cache", mpc_cold, mpc_cold / mpc_warm,
                              "× (the first run's compiling)",
                              notes="the compiled kernels cache on disk (~/.cache/space-manipulator/numba): a "
                                    "machine compiles once"))

    meta = {
        "python": platform.python_version(), "platform": platform.platform(), "processor": platform.processor(),
        "numpy": np.__version__, "mujoco": mujoco.__version__, "gymnasium": gym.__version__,
        "pinned_core": pinned, "cores_at_start": sorted(start_cores) if start_cores else None,
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "quick": quick, "repeats": repeats, "dme_latency_raw_s": lat, "twin_task_latency_s": latency,
        "twin_vs_mujoco": accuracy, "solver": solver_meta, "twin_vector": twin_results, "mpc": mpc,
    }
    if start_cores:
        os.sched_setaffinity(0, start_cores)
    return {"figures": [asdict(f) for f in figures], "meta": meta}


def _fmt(x: float) -> str:
    if x != x:  # NaN
        return ""
    if abs(x) >= 100:
        return f"{x:,.0f}"
    if abs(x) >= 10:
        return f"{x:.1f}"
    return f"{x:.3g}"


def markdown_table(results: dict[str, Any]) -> str:
    """The figures as a markdown table."""
    lines = ["| Benchmark | Value | Unit | Anchor | Anchor value | Ratio | Goal | Notes |",
             "|---|---:|---|---|---:|---:|---|---|"]
    for f in results["figures"]:
        ratio = f"{_fmt(f['ratio'])} {f['ratio_label']}".strip() if f["ratio"] == f["ratio"] else ""
        goal = f["goal"] + ("" if f["met"] is None else (" ✓" if f["met"] else " ✗"))
        lines.append(f"| {f['name']} | {_fmt(f['value'])} | {f['unit']} | {f['anchor_name']} | "
                     f"{_fmt(f['anchor_value'])} | {ratio} | {goal} | {f['notes']} |")
    meta = results["meta"]
    lines.append("")
    lines.append(f"One process pinned to core {meta['pinned_core']} (PPO and solver rows: up to 2 cores), best of "
                 f"{meta['repeats']} repeats; load average at the end {meta['load_average']}; "
                 f"numpy {meta['numpy']}, mujoco {meta['mujoco']}, gymnasium {meta['gymnasium']}.")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from envs.cli import OneLineParser

    parser = OneLineParser(prog="python -m evaluate.benchmark", description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats and shorter runs (seconds, noisier)")
    parser.add_argument("--solver", action="store_true",
                        help="also measure the solver on 2 workers and from fresh processes (about 2 minutes; "
                             "nothing else should run on the cores)")
    parser.add_argument("--solver-chunk", type=int, default=128, metavar="N",
                        help="tasks per chunk of the solver's tasks/min row (default 128)")
    parser.add_argument("--twin-tasks", type=int, default=None, metavar="N",
                        help="tasks of the twin-vs-MuJoCo row (default 20, --quick 5)")
    parser.add_argument("--json", metavar="PATH", help="write the results (figures, repeats, metadata) as JSON")
    parser.add_argument("--twin-envs", default="256", metavar="N[,N...]",
                        help="batch sizes of the twin vector env rows (default 256)")
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    try:
        twin_envs = tuple(int(n) for n in args.twin_envs.split(",") if n.strip())
        if not twin_envs or any(n < 1 for n in twin_envs):
            raise ValueError
    except ValueError:
        parser.error(f"--twin-envs expects positive integers separated by commas, got {args.twin_envs!r}")
    if args.solver_chunk < 1 or (args.twin_tasks is not None and args.twin_tasks < 1):
        parser.error("--solver-chunk and --twin-tasks must be at least 1")
    if args.json and not os.path.isdir(os.path.dirname(os.path.abspath(args.json))):
        parser.error(f"--json: no folder for {args.json!r}")
    results = run(quick=args.quick, solver=args.solver, log=lambda msg: print(msg, file=sys.stderr, flush=True),
                  twin_envs=twin_envs, twin_tasks=args.twin_tasks or (5 if args.quick else 20),
                  solver_chunk=args.solver_chunk)
    print(markdown_table(results))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=1)
            f.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
