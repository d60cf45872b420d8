"""Off-line optimal null-space profile: the stand-in for the paper's SCGRA (§4.2).

For one task, the null-space speed s(t) [rad/s] along the unit null vector n(q) of J* is a
clamped cubic B-spline with ``n_coef`` coefficients over [0, T]; at agent step k the action
is s(t_{k+1}) n(q_k)/ν_max, which the env ramps to over the step. The redundancy is
one-dimensional (3 joints, 2-D hand task), so one direction suffices.

**Solved on the twin, batched.** :class:`ProfileSolver` minimizes the episode torque of
many tasks × restarts at once on the differentiable twin (``envs.twin``), with exact
gradients by reverse-mode autograd through the whole closed loop and a per-row L-BFGS with
its own Armijo backtracking (:class:`BatchedLBFGS`), so that one hard task never holds up
the batch. The objective is the twin's smooth torque ∫Σ(√(τ² + ε²) − ε)dt plus penalties on
hand errors beyond 80 % of the env's success limits. The optimum branches (different final
arm configurations and base rotations), so every task gets ``restarts`` starts: the zero
profile (pinv), the reaction-null-space profile (``rns``, least-squares fitted), a caller's
guess, and random profiles. It runs in two phases:

1. every restart on the twin with a coarser control tick (``coarse_control_dt``; the torque
   of the same profile changes by about 0.1 %, at a fraction of the cost);
2. the ``keep`` best restarts of each task refined on the exact twin (the env's 5 ms tick).

The best restart that succeeds in the twin is replayed in MuJoCo (:func:`replay`); what is
stored and reported is that replay's ``episode_torque``, the env's metric. If the replay
fails, the next-best restart is replayed.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from scipy.interpolate import BSpline

from envs.twin import Twin, TwinSettings, TwinState, TwinTasks, damped_pinv
from policies.base import Policy, rollout, unwrap
from policies.reaction_null_space import ReactionNullSpace, reaction_null_speed

DEFAULT_CACHE = os.path.join(os.path.dirname(__file__), "pretrained", "optimal_cache.json")
RESTART_KINDS = ("zero", "rns", "initial", "random")


def spline_basis(n_coef: int, duration: float, times: np.ndarray) -> np.ndarray:
    """Clamped cubic B-spline basis [len(times) × n_coef] on [0, duration]."""
    degree = 3
    inner = np.linspace(0.0, duration, n_coef - degree + 1)
    knots = np.r_[[0.0] * degree, inner, [duration] * degree]
    return BSpline.design_matrix(np.clip(times, 0.0, duration), knots, degree).toarray()


def agent_step_basis(n_coef: int, env: gym.Env | TwinSettings) -> np.ndarray:
    """The basis [n_steps × n_coef] at the end of each agent step, where replay samples s(t)."""
    base = env if isinstance(env, TwinSettings) else unwrap(env)
    n_steps = int(round(base.duration / base.agent_dt))
    return spline_basis(n_coef, base.duration, (np.arange(n_steps) + 1) * base.agent_dt)


class NullProfilePolicy(Policy):
    """Replays a null-speed profile s(t_k) [rad/s], one value per agent step."""

    name = "optimal"

    def __init__(self, speeds: np.ndarray) -> None:
        super().__init__()
        self.speeds = np.asarray(speeds, dtype=float)

    def _action(self, observation: np.ndarray) -> np.ndarray:
        env = self._bound_env()
        k = min(env.step_count, len(self.speeds) - 1)
        return self.speeds[k] * env.null_vector() / env.nu_max


def task_key(env: gym.Env) -> str:
    """Hash of the task and every env setting that changes the rollout."""
    base = unwrap(env)
    payload = {
        "q0": np.round(base.task.q0, 12).tolist(),
        "target": np.round(base.task.target, 12).tolist(),
        "duration": base.duration, "agent_dt": base.agent_dt, "control_dt": base.control_dt,
        "nu_max": base.nu_max, "gains": [base.k_e, base.k_p, base.k_v],
        "timestep": float(base.model.opt.timestep), "params": [base.params.masses.tolist(),
                                                                base.params.inertias_zz.tolist(),
                                                                base.params.link_lengths.tolist(),
                                                                base.params.mount_offset],
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:16]


_KEY_ENVS: dict[str, gym.Env] = {}


def task_key_for(seed: int | None, **env_kwargs: Any) -> str:
    """:func:`task_key` of random-task ``seed`` (None: the reference task) under ``env_kwargs``."""
    import envs  # noqa: F401

    task = "reference" if seed is None else "random"
    name = json.dumps([task, env_kwargs], sort_keys=True)
    if name not in _KEY_ENVS:
        _KEY_ENVS[name] = gym.make("envs:SpaceManipulator-v0", task=task, **env_kwargs).unwrapped
    env = _KEY_ENVS[name]
    env.reset(seed=seed)
    return task_key(env)


# ------------------------------------------------------------------------ optimizer
class BatchedLBFGS:
    """L-BFGS on B independent problems at once, each with its own memory and line search.

    Ask/tell: :meth:`ask` gives every row's next trial point [B×n]; :meth:`tell` takes the
    objective [B] and gradient [B×n] there. A row accepts its trial when it satisfies the
    Armijo condition and then takes a new L-BFGS direction (two-loop recursion on its own
    last ``memory`` pairs); otherwise it backtracks with a safeguarded quadratic step. So
    every evaluation of the batch serves every row, whatever stage its search is at. The
    iterates stay in the box [−bound, bound] by projection, and a coordinate held at a bound
    (its descent would leave the box) drops out of the direction, so that the free ones still
    take full steps.

    Attributes:
        x, f, g: each row's best (accepted) point, objective and gradient.
        accepted: [B] accepted steps so far.
    """

    def __init__(self, x0: torch.Tensor, f0: torch.Tensor, g0: torch.Tensor, memory: int = 8, bound: float = 1.0,
                 first_step: float = 0.05, max_step: float = 0.3) -> None:
        B, n = x0.shape
        self.x, self.f, self.g = x0.clone(), f0.clone(), g0.clone()
        self.bound, self.first_step, self.max_step = float(bound), float(first_step), float(max_step)
        self.m = int(memory)
        self.S = torch.zeros(B, self.m, n, dtype=x0.dtype)
        self.Y = torch.zeros_like(self.S)
        self.rho = torch.zeros(B, self.m, dtype=x0.dtype)
        self.count = torch.zeros(B, dtype=torch.int64)
        self.head = torch.zeros(B, dtype=torch.int64)
        self.accepted = torch.zeros(B, dtype=torch.int64)
        self.alpha = torch.ones(B, dtype=x0.dtype)
        self.d = self._direction(self.g)
        self.gtd = (self.g * self.d).sum(1)
        self._trial: torch.Tensor | None = None

    def _direction(self, g: torch.Tensor) -> torch.Tensor:
        """−H g by the two-loop recursion over each row's stored pairs, capped at ``max_step``;
        zero in the coordinates held at a bound (of ``self.x``)."""
        rows = torch.arange(g.shape[0])
        held = ((self.x >= self.bound) & (g < 0)) | ((self.x <= -self.bound) & (g > 0))
        g = torch.where(held, 0.0, g)
        q = g.clone()
        alphas = []
        for j in range(self.m):  # newest to oldest
            slot = (self.head - 1 - j) % self.m
            valid = (j < self.count).to(g.dtype)
            s, y = self.S[rows, slot], self.Y[rows, slot]
            a = valid * self.rho[rows, slot] * (s * q).sum(1)
            q = q - a[:, None] * y
            alphas.append((a, s, y, valid, slot))
        newest = (self.head - 1) % self.m
        s, y = self.S[rows, newest], self.Y[rows, newest]
        gamma = torch.where(self.count > 0, (s * y).sum(1) / torch.clamp((y * y).sum(1), min=1e-300),
                            self.first_step / torch.clamp(g.abs().amax(1), min=1e-12))
        r = gamma[:, None] * q
        for a, s, y, valid, slot in reversed(alphas):  # oldest to newest
            b = valid * self.rho[rows, slot] * (y * r).sum(1)
            r = r + (a - b)[:, None] * s
        d = torch.where(held, 0.0, -r)
        scale = torch.clamp(self.max_step / torch.clamp(d.abs().amax(1), min=1e-300), max=1.0)
        return d * scale[:, None]

    def ask(self) -> torch.Tensor:
        """Every row's trial point [B×n]."""
        self._trial = torch.clamp(self.x + self.alpha[:, None] * self.d, -self.bound, self.bound)
        return self._trial

    def tell(self, f: torch.Tensor, g: torch.Tensor) -> None:
        """Objective [B] and gradient [B×n] at the last :meth:`ask`."""
        x_t = self._trial
        finite = torch.isfinite(f) & torch.isfinite(g).all(1)
        ok = finite & (f <= self.f + 1e-4 * self.alpha * self.gtd)
        # accepted rows: store the pair, move, take a new direction
        s, y = x_t - self.x, g - self.g
        sy = (s * y).sum(1)
        store = ok & (sy > 1e-12 * torch.linalg.vector_norm(s, dim=1) * torch.linalg.vector_norm(y, dim=1))
        rows = torch.arange(len(f))[store]
        slot = self.head[store]
        self.S[rows, slot], self.Y[rows, slot], self.rho[rows, slot] = s[store], y[store], 1.0 / sy[store]
        self.head = torch.where(store, (self.head + 1) % self.m, self.head)
        self.count = torch.where(store, torch.clamp(self.count + 1, max=self.m), self.count)
        self.x = torch.where(ok[:, None], x_t, self.x)
        self.f = torch.where(ok, f, self.f)
        self.g = torch.where(ok[:, None], g, self.g)
        self.accepted += ok.long()
        d_new = self._direction(self.g)
        gtd_new = (self.g * d_new).sum(1)
        uphill = gtd_new >= 0  # a bad curvature pair: forget the memory, steepest descent
        if bool((ok & uphill).any()):
            reset = ok & uphill
            self.count = torch.where(reset, 0, self.count)
            d_new = torch.where(reset[:, None], self._direction(self.g), d_new)
            gtd_new = (self.g * d_new).sum(1)
        self.d = torch.where(ok[:, None], d_new, self.d)
        self.gtd = torch.where(ok, gtd_new, self.gtd)
        # rejected rows: backtrack (quadratic interpolation, kept within [0.1, 0.5] of the step)
        f_safe = torch.where(finite, f, self.f + 1.0)
        denom = 2.0 * (f_safe - self.f - self.alpha * self.gtd)
        quad = -self.gtd * self.alpha**2 / torch.clamp(denom, min=1e-300)
        shrunk = torch.clamp(quad, min=0.1 * self.alpha, max=0.5 * self.alpha)
        shrunk = torch.where(finite, shrunk, 0.1 * self.alpha)
        self.alpha = torch.where(ok, torch.ones_like(self.alpha), shrunk)


# --------------------------------------------------------------------------- solver
@dataclass(frozen=True)
class SolverConfig:
    """Settings of :class:`ProfileSolver` (see the module docstring).

    Args:
        n_coef: B-spline coefficients of the null-speed profile (≥ 4).
        restarts: starts per task (≥ 2): zero, rns, the caller's guess if any, then random.
        random_scales: half-widths [rad/s] of the uniform random starts, cycled.
        coarse_control_dt: control tick [s] of phase 1's twin.
        coarse_evals: batched evaluations in phase 1.
        keep: restarts per task refined in phase 2.
        fine_evals: batched evaluations in phase 2, on the exact twin.
        error_weight: penalty [N·m·s per cm²] on hand errors past 80 % of the success limits.
        memory: L-BFGS pairs per row.
        bound: |coefficient| bound [rad/s] (so |s(t)| ≤ bound).
        seed: seed of the random starts.
    """

    n_coef: int = 12
    restarts: int = 8
    random_scales: tuple[float, ...] = (0.15, 0.3, 0.5)
    coarse_control_dt: float = 0.05
    coarse_evals: int = 50
    keep: int = 2
    fine_evals: int = 8
    error_weight: float = 1e3
    memory: int = 8
    bound: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.n_coef < 4:
            raise ValueError(f"n_coef must be at least 4 for a cubic B-spline, got {self.n_coef}")
        if self.restarts < 2 or not 1 <= self.keep <= self.restarts:
            raise ValueError(f"need restarts ≥ 2 and 1 ≤ keep ≤ restarts, got {self.restarts}, {self.keep}")
        if self.coarse_evals < 1 or self.fine_evals < 0:
            raise ValueError("coarse_evals must be ≥ 1 and fine_evals ≥ 0")


@dataclass
class Solution:
    """The solver's best profile for one task.

    Attributes:
        coefficients: [n_coef] B-spline coefficients [rad/s].
        twin_torque: its episode torque in the exact twin [N·m·s].
        twin_success: whether the twin episode met the env's success conditions.
        restart: index of the winning start; ``kind`` its type (see :data:`RESTART_KINDS`).
        candidates: every kept restart's (coefficients, twin torque, success, restart, kind), best first.
    """

    coefficients: np.ndarray
    twin_torque: float
    twin_success: bool
    restart: int
    kind: str
    candidates: list[tuple[np.ndarray, float, bool, int, str]] = field(default_factory=list, repr=False)


class ProfileSolver:
    """Batched multi-start optimizer of null-speed profiles on the twin.

    Args:
        settings: the env settings (``TwinSettings.from_env(env)``); phase 2 uses them as they are.
        config: :class:`SolverConfig`.
        model: the MJCF model (default: the bundled one).
        compile: compile the twins' ticks (worth it from a few dozen tasks on).
    """

    def __init__(self, settings: TwinSettings | None = None, config: SolverConfig | None = None,
                 model: Any = None, compile: bool = False) -> None:
        self.settings = settings or TwinSettings()
        self.config = config or SolverConfig()
        self.fine = Twin(model, self.settings, compile=compile)
        coarse_dt = max(self.config.coarse_control_dt, self.settings.control_dt)
        coarse_settings = self.settings.with_tick(coarse_dt)
        self.coarse = Twin(model, coarse_settings, compile=compile) if coarse_settings != self.settings else self.fine
        self.basis = torch.as_tensor(agent_step_basis(self.config.n_coef, self.settings), dtype=torch.float64)
        self.evaluations = 0

    # -------------------------------------------------------------------- objective
    def objective(self, twin: Twin, tasks: TwinTasks, coefficients: torch.Tensor, state: TwinState | None = None,
                  grad: bool = True) -> tuple[torch.Tensor, torch.Tensor | None, Any]:
        """(f [B], ∂f/∂c [B×n_coef] or None, the twin Outcome) for coefficient rows [B×n_coef]."""
        cfg, c = self.settings, self.config
        self.evaluations += 1
        with torch.enable_grad() if grad else torch.no_grad():
            x = coefficients.detach().clone().requires_grad_(grad)
            out = twin.rollout(tasks, twin.null_speed_policy(x @ self.basis.T), state=state)
            final_excess = torch.relu(out.final_error - 0.8 * cfg.success_final_error)
            max_excess = torch.relu(out.max_error - 0.8 * cfg.success_max_error)
            f = out.smooth_torque + c.error_weight * ((100 * final_excess) ** 2 + (100 * max_excess) ** 2)
            f = torch.where(out.diverged, torch.full_like(f, float("inf")), f)
            g = None
            if grad:
                (g,) = torch.autograd.grad(torch.where(out.diverged, 0.0, f).sum(), x)
        return f.detach(), g, out

    def minimize(self, twin: Twin, tasks: TwinTasks, x0: torch.Tensor, evals: int,
                  state: TwinState | None) -> BatchedLBFGS:
        f0, g0, _ = self.objective(twin, tasks, x0, state)
        opt = BatchedLBFGS(x0, f0, torch.nan_to_num(g0), memory=self.config.memory, bound=self.config.bound)
        for _ in range(evals - 1):
            f, g, _ = self.objective(twin, tasks, opt.ask(), state)
            opt.tell(f, g)
        return opt

    # ----------------------------------------------------------------------- starts
    def rns_coefficients(self, tasks: TwinTasks, state: TwinState | None = None) -> torch.Tensor:
        """Least-squares B-spline fit [B×n_coef] of the null speed ``rns`` commands (on the coarse twin)."""
        twin, law = self.coarse, ReactionNullSpace()
        speeds = torch.zeros(tasks.size, self.basis.shape[0], dtype=torch.float64)

        def policy(st: TwinState, tk: TwinTasks) -> torch.Tensor:
            n = twin.null_vector(st)
            s = reaction_null_speed(st.terms.F, damped_pinv(twin.jacobian(st)), twin.desired_hand_velocity(st, tk), n,
                                    law.gain, law.damping, law.max_speed)
            k = torch.clamp(st.step, max=speeds.shape[1] - 1)
            speeds[torch.arange(tk.size), k] = torch.where(twin.done(st), speeds[torch.arange(tk.size), k], s)
            return s[:, None] * n / twin.settings.nu_max

        with torch.no_grad():
            twin.rollout(tasks, policy, state=state)
        first = 0 if state is None else int(state.step.min())
        # numpy's LAPACK: torch's (MKL) gelsy answers the same call differently at the last bit
        # from one call to the next, which would make runs (in-process against Ray) differ.
        fit = np.linalg.lstsq(self.basis[first:].numpy(), speeds[:, first:].T.numpy(), rcond=None)[0]
        return torch.as_tensor(fit.T.copy())

    def starts(self, tasks: TwinTasks, initial: torch.Tensor | None = None, state: TwinState | None = None,
               task_seeds: list[int | None] | None = None) -> tuple[torch.Tensor, list[str]]:
        """Start coefficients [B×restarts×n_coef] and each start's kind.

        Each task's random starts come from its own generator, seeded by (``config.seed``,
        its task seed), so a task's result does not depend on the batch it is solved in.
        """
        c = self.config
        B, n = tasks.size, c.n_coef
        kinds = ["zero", "rns"] + (["initial"] if initial is not None else [])
        kinds += ["random"] * (c.restarts - len(kinds))
        kinds = kinds[:c.restarts]
        x = torch.zeros(B, c.restarts, n, dtype=torch.float64)
        x[:, 1] = torch.clamp(self.rns_coefficients(tasks, state), -c.bound, c.bound)
        if initial is not None and c.restarts > 2:
            x[:, 2] = torch.clamp(torch.as_tensor(initial, dtype=torch.float64).reshape(B, n), -c.bound, c.bound)
        randoms = [i for i, kind in enumerate(kinds) if kind == "random"]
        scales = np.array([c.random_scales[j % len(c.random_scales)] for j in range(len(randoms))])
        for b, seed in enumerate(task_seeds if task_seeds is not None else range(B)):
            rng = np.random.default_rng([c.seed, 0 if seed is None else int(seed) + 1])  # 0: the reference task
            draws = rng.uniform(-1.0, 1.0, (len(randoms), n)) * scales[:, None]
            x[b, randoms] = torch.as_tensor(draws, dtype=torch.float64)
        return x, kinds

    # ------------------------------------------------------------------------ solve
    def solve(self, tasks: TwinTasks, initial: torch.Tensor | None = None, state: TwinState | None = None,
              task_seeds: list[int | None] | None = None) -> list[Solution]:
        """The best profile of each task (from its start, or from ``state`` mid-episode).

        Args:
            tasks: B tasks.
            initial: [B×n_coef] optional guesses, one start each.
            state: optional mid-episode twin states [B] (e.g. ``Twin.state_from_env``); the
                profile's steps before each row's step are then unused.
            task_seeds: the tasks' seeds, which seed their random starts (default: 0 … B − 1).
        """
        c = self.config
        B, R, K = tasks.size, c.restarts, c.keep
        x0, kinds = self.starts(tasks, initial, state, task_seeds)
        rows = torch.arange(B).repeat_interleave(R)
        rep_state = None if state is None else state.index(rows)
        coarse = self.minimize(self.coarse, tasks.index(rows), x0.reshape(B * R, -1), c.coarse_evals, rep_state)
        f_coarse = coarse.f.reshape(B, R)
        best = torch.argsort(f_coarse, dim=1)[:, :K]  # [B×K] restart indices
        pick = (torch.arange(B)[:, None] * R + best).reshape(-1)
        x1 = coarse.x[pick]
        rows_k = torch.arange(B).repeat_interleave(K)
        fine_state = None if state is None else state.index(rows_k)
        if c.fine_evals > 0:
            x1 = self.minimize(self.fine, tasks.index(rows_k), x1, c.fine_evals, fine_state).x
        _, _, out = self.objective(self.fine, tasks.index(rows_k), x1, fine_state, grad=False)
        torque = out.torque.reshape(B, K)
        success = out.success.reshape(B, K)
        solutions = []
        for i in range(B):
            order = sorted(range(K), key=lambda k: (not bool(success[i, k]), float(torque[i, k])))
            cands = [(x1[i * K + k].numpy().copy(), float(torque[i, k]), bool(success[i, k]), int(best[i, k]),
                      kinds[int(best[i, k])]) for k in order]
            coef, tq, ok, restart, _ = cands[0]
            solutions.append(Solution(coefficients=coef, twin_torque=tq, twin_success=ok, restart=restart,
                                      kind=kinds[restart], candidates=cands))
        return solutions


# ---------------------------------------------------------------------------- replay
def replay(env: gym.Env, coefficients: np.ndarray) -> dict[str, Any]:
    """The env's final info for the profile ``coefficients`` on the env's current task (MuJoCo)."""
    base = unwrap(env)
    speeds = agent_step_basis(len(coefficients), env) @ np.asarray(coefficients, dtype=float)
    return rollout(env, NullProfilePolicy(speeds), {"q0": base.task.q0.copy(), "target": base.task.target.copy()})


# ----------------------------------------------------------------------------- cache
@dataclass
class CachedProfile:
    """One task's optimum as stored in the cache; torques are MuJoCo-measured [N·m·s].

    Attributes:
        task_key: :func:`task_key` of the task and env settings.
        seed: the random-task seed (None: the reference task).
        n_coef, coefficients: the profile.
        episode_torque: the MuJoCo replay's ``episode_torque``.
        pinv_torque: the zero action's, on the same task.
        success: the replay's ``success``.
        restart_kind: which start won (``zero``, ``rns``, ``initial`` or ``random``).
        twin_torque: the exact twin's torque of the same profile.
        base_attitude_change: the replay's base rotation [rad].
    """

    task_key: str
    seed: int | None
    n_coef: int
    coefficients: list[float]
    episode_torque: float
    pinv_torque: float
    success: bool
    restart_kind: str
    twin_torque: float
    base_attitude_change: float

    @property
    def ratio(self) -> float:
        return self.episode_torque / self.pinv_torque


def measure(env: gym.Env, solution: Solution, seed: int | None) -> CachedProfile:
    """Replay ``solution`` on the env's current task in MuJoCo: the first candidate whose replay
    succeeds (the best one's, unsuccessful, if none does)."""
    from policies.pinv import PseudoInverse

    base = unwrap(env)
    key = task_key(env)
    options = {"q0": base.task.q0.copy(), "target": base.task.target.copy()}
    pinv = rollout(env, PseudoInverse(), options)["episode_torque"]
    candidates = solution.candidates or [(solution.coefficients, solution.twin_torque, solution.twin_success,
                                          solution.restart, solution.kind)]
    tried = []
    for candidate in candidates:
        tried.append((candidate, replay(env, candidate[0])))
        if tried[-1][1]["success"]:
            break
    (coefficients, twin_torque, _, _, kind), info = tried[-1] if tried[-1][1]["success"] else tried[0]
    return CachedProfile(task_key=key, seed=seed, n_coef=len(coefficients),
                         coefficients=[float(v) for v in coefficients], episode_torque=float(info["episode_torque"]),
                         pinv_torque=float(pinv), success=bool(info["success"]), restart_kind=kind,
                         twin_torque=float(twin_torque), base_attitude_change=float(info["base_attitude_change"]))


def load_cache(path: str) -> dict[str, dict[str, Any]]:
    """The cache as {task_key: entry}; empty if the file does not exist."""
    if not os.path.exists(path):
        return {}
    with open(path) as f:
        return json.load(f)


def store_results(path: str, results: list[CachedProfile]) -> None:
    """Add or replace tasks in the cache file (written atomically, keys sorted)."""
    cache = load_cache(path)
    for result in results:
        cache[result.task_key] = asdict(result)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w") as f:
        json.dump(cache, f, indent=1, sort_keys=True)
        f.write("\n")
    os.replace(tmp, path)


class OptimalControl(NullProfilePolicy):
    """The optimized profile for whatever task the bound env holds, from a cache.

    On ``reset(env)`` it looks the task up in the JSON cache (keyed by :func:`task_key`)
    and, if missing and ``solve_missing`` is set, solves it on the twin (about a minute,
    most of it compiling; ``compile=False`` runs the twin eagerly) and stores it.
    """

    name = "optimal"

    def __init__(self, cache_path: str = DEFAULT_CACHE, solve_missing: bool = True,
                 config: SolverConfig | None = None, compile: bool = True) -> None:
        super().__init__(np.zeros(1))
        self.cache_path = cache_path
        self.solve_missing = solve_missing
        self.config = config or SolverConfig()
        self.compile = bool(compile)
        self.last_result: CachedProfile | None = None

    def reset(self, env: gym.Env) -> None:
        super().reset(env)
        key = task_key(env)
        cache = load_cache(self.cache_path)
        if key in cache:
            self.last_result = CachedProfile(**cache[key])
        elif self.solve_missing:
            # Solve and measure on a private copy so the caller's env keeps its state and episode.
            base = unwrap(env)
            scratch = type(base)(**{**base.constructor_kwargs, "render_mode": None})
            scratch.reset(options={"q0": base.task.q0, "target": base.task.target})
            solver = ProfileSolver(TwinSettings.from_env(scratch), self.config, model=scratch.model,
                                   compile=self.compile)
            solution = solver.solve(solver.fine.tasks(base.task.q0[None], base.task.target[None]))[0]
            self.last_result = measure(scratch, solution, seed=None)
            scratch.close()
            store_results(self.cache_path, [self.last_result])
        else:
            raise KeyError(f"task {key} is not in the optimal-control cache {self.cache_path}")
        self.speeds = agent_step_basis(self.last_result.n_coef, self.env) @ np.asarray(self.last_result.coefficients)
