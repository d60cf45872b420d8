"""The benchmark's timed functions: each returns wall times [s] or a dict of measured numbers, no table row."""

from __future__ import annotations

import os
import sys
import time
from typing import Any, Callable

import gymnasium as gym
import mujoco
import numpy as np

import envs  # noqa: F401  (registers SpaceManipulator-v0)
from envs import dme, kernel, metrics
from envs.settings import DEFAULT_XML
from envs.space_manipulator import SpaceManipulatorEnv
from envs.seeds import TRAINING_SEED_START, VALIDATION_SEEDS
from policies import compiled as policies_compiled
from policies.dme_expert import DMEExpert, DMEGradient


def best_of(repeats: int, run: Callable[[], float]) -> tuple[float, list[float]]:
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
def usable_cores() -> set[int] | None:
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


def mpc_decision_times(seeds: list[int], spec: str = "mpc") -> dict[str, float]:
    """``mpc`` (or ``spec``, e.g. ``mpc-path``; its defaults, in the env its ``env_kwargs`` make) in MuJoCo on
    ``seeds``: ms per decision (the episodes' first decisions, and every later one), ms of computation per 10 s
    episode, and the median torque ratio to pinv over the tasks both solve."""
    from evaluate.rollout import run_episode
    from policies import PseudoInverse, make_policy

    mpc = make_policy(spec)
    env = gym.make("SpaceManipulator-v0", task="random", **getattr(mpc, "env_kwargs", {}))
    card = gym.make("SpaceManipulator-v0", task="random")
    run_episode(mpc, env, seed=seeds[0])  # loads the compiled code and the network
    first, later, totals, torque, pinv_torque = [], [], [], [], []
    for seed in seeds:
        done = len(mpc.decision_seconds)
        info = run_episode(mpc, env, seed=seed).info
        pinv = run_episode(PseudoInverse(), card, seed=seed).info
        times = 1e3 * np.array(mpc.decision_seconds[done:])
        first.append(times[0])
        later.extend(times[1:])
        totals.append(times.sum())
        torque.append(info["episode_torque"] if info["success"] else np.nan)
        pinv_torque.append(pinv["episode_torque"] if pinv["success"] else np.nan)
    env.close()
    card.close()
    return {"first_median_ms": float(np.median(first)), "first_max_ms": float(np.max(first)),
            "later_median_ms": float(np.median(later)), "later_p99_ms": float(np.percentile(later, 99)),
            "later_max_ms": float(np.max(later)), "episode_median_ms": float(np.median(totals)),
            "episode_max_ms": float(np.max(totals)),
            "median_to_pinv": metrics.median(metrics.paired_ratios(np.array(torque), np.array(pinv_torque))),
            "episodes": len(seeds)}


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
