"""The physical limit of a task: the least ∫Σ|τᵢ|dt any joint torque can achieve, as an OCP (CasADi + IPOPT).

Direct multiple shooting on the full free-floating model (:mod:`policies.limit.model`):

    minimize    Σ_k Δt Σ_i (s⁺_ki + s⁻_ki)                 (∫Σ|τᵢ|dt with L1 slacks, τ = s⁺ − s⁻)
    subject to  x_0 = (q̃(0), 0)                          (the task's start at rest: zero momentum)
                x_{k+1} = Φ(x_k, τ_k)                      (``substeps`` RK4 steps of Δt/substeps, τ held)
                0 ≤ s⁺, s⁻ ≤ τ_max                         (so |τᵢ| ≤ τ_max)
                tube = 0: p(q̃_k) = p_ref(t_k), k = 1 … N   (exact tracking at the nodes)
                tube > 0: ‖p − p_ref‖ ≤ tube at every substep's end
                ‖p(q̃_N) − target‖ ≤ final

Φ is lifted: every RK4 step's node, stage states and stage accelerations a_j are variables, bound by
RK4's tableau (linear) and by eq. 1 at each stage, M(q̃_j) a_j + h(q̃_j, q̃̇_j) = Bτ (``FreeFloatingModel.
residual``): at a solution the nodes are the explicit RK4 steps', and every nonlinear constraint involves
one stage's 21 numbers, which keeps IPOPT's exact Hessian cheap. N intervals of one torque each (N divides
the agent steps, so that the torque changes only where an agent could change it). IPOPT (CasADi's bundled
build, MUMPS) solves it with CasADi's exact Hessian. Warm starts are MuJoCo trajectories of env policies
(``pinv``, and ``optimal``: the cached best null-speed profile); the better converged solution is kept.
The tube binds at the nodes only: between them MuJoCo's ticks may stray past it by the motion within a
step (0.08 mm for the reference task's 5 mm tube), so keep a margin to the env's rule. :func:`solve_task` replays the winner in MuJoCo
(:func:`policies.limit.replay.replay_torques`): the reported torque is MuJoCo's.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from policies.base import unwrap
from policies.limit.config import CONVERGED, WARM_STARTS, LimitConfig, config_dict  # noqa: F401 (the OCP's options)
from policies.limit.model import N_Q, N_U, N_X, FreeFloatingModel
from policies.limit.replay import ReplayResult, record_policy, replay_torques, ticks_per_interval

@dataclass(frozen=True)
class OCPSolution:
    """One IPOPT solve.

    Attributes:
        torques: [N, 3] N·m; states: [N + 1, 12] the OCP's (q̃, q̃̇) at the nodes.
        objective: the OCP's ∫Σ|τᵢ|dt [N·m·s] of ``torques`` (its own model).
        status: IPOPT's return status; converged: it is one of :data:`CONVERGED`.
        iterations: IPOPT's iterations; solve_time: s of wall time in IPOPT; cpu_time: s of this process's CPU
            time in it (one core: the figure a loaded machine does not inflate).
        warm_start: the policy whose trajectory started it.
    """

    torques: np.ndarray
    states: np.ndarray
    objective: float
    status: str
    converged: bool
    iterations: int
    solve_time: float
    cpu_time: float
    warm_start: str


class LimitOCP:
    """The OCP of one task on one plant (the env's after ``reset``: its task and model).

    Args:
        env: a ``SpaceManipulator-v0`` after ``reset`` on the task.
        config: the options.
    """

    def __init__(self, env: gym.Env, config: LimitConfig) -> None:
        import casadi as ca

        base = unwrap(env)
        self.config = config
        s = base.settings
        ticks_per_interval(env, config.n_intervals)  # checks that N divides the agent steps
        N, sub = config.n_intervals, config.substeps
        self.dt = s.duration / N
        self.model = FreeFloatingModel.from_model(base.model)
        self.x0 = np.r_[base.data.qpos, np.zeros(N_Q)]
        if np.any(base.data.qvel):
            raise ValueError("the OCP starts at rest: reset the env first")
        self.target = base.task.target.copy()
        times = np.arange(1, N * sub + 1) * (self.dt / sub)  # every substep's end
        ref = np.array([base.profile(t)[0] for t in times]).T  # [2, N·sub]

        M = N * sub  # RK4 steps of h each: the shooting nodes are every substep's end
        h = self.dt / sub
        self._hold = np.kron(np.eye(N), np.ones((1, sub)))  # [N, M]: interval k's torque over its substeps
        opti = ca.Opti()
        X = opti.variable(N_X, M + 1)
        S = opti.variable(N_X, 3 * M)  # each RK4 step's stage states 2-4 (lifted RK4)
        A = opti.variable(N_Q, 4 * M)  # and its four stages' accelerations
        Sp, Sm = opti.variable(N_U, N), opti.variable(N_U, N)
        tau = Sp - Sm
        xi, stage = X[:, :-1], [X[:, :-1]] + [S[:, j::3] for j in range(3)]
        acc = [A[:, j::4] for j in range(4)]
        k = [ca.vertcat(stage[j][N_Q:, :], acc[j]) for j in range(4)]  # ẋ at each stage
        opti.subject_to(X[:, 0] == self.x0)
        for j, c in enumerate((0.5, 0.5, 1.0)):  # x_j+1 = x + c h k_j: RK4's tableau, linear in the variables
            opti.subject_to(ca.vec(stage[j + 1] - xi - c * h * k[j]) == 0)
        opti.subject_to(ca.vec(X[:, 1:] - xi - (h / 6.0) * (k[0] + 2 * k[1] + 2 * k[2] + k[3])) == 0)
        # eq. 1 at every stage: M(q̃_j) a_j + h(q̃_j, q̃̇_j) = Bτ (the only nonlinear dynamics; 21 numbers each)
        tau_m = ca.mtimes(tau, ca.sparsify(ca.DM(self._hold)))
        residual = self.model.residual.map(4 * M)(ca.horzcat(*[st[:N_Q, :] for st in stage]),
                                                  ca.horzcat(*[st[N_Q:, :] for st in stage]), ca.horzcat(*acc),
                                                  ca.repmat(tau_m, 1, 4))
        opti.subject_to(ca.vec(residual) == 0)
        bound = config.torque_limit
        for var in (Sp, Sm):
            opti.subject_to(opti.bounded(0, ca.vec(var), bound) if math.isfinite(bound) else ca.vec(var) >= 0)
        hands = self.model.hand.map(M)(X[:N_Q, 1:])  # [2, M]: every substep's end
        if config.tube > 0:
            d = hands - ref
            opti.subject_to(ca.vec(ca.sum1(d * d)) / config.tube ** 2 <= 1)
        else:
            opti.subject_to(ca.vec(hands[:, sub - 1::sub] - ref[:, sub - 1::sub]) == 0)
        e = self.model.hand(X[:N_Q, M]) - self.target
        opti.subject_to(ca.dot(e, e) / config.final ** 2 <= 1)
        opti.minimize(self.dt * (ca.sum1(ca.sum2(Sp)) + ca.sum1(ca.sum2(Sm))))
        opti.solver("ipopt", {"expand": False, "print_time": False}, config.ipopt_options())
        self.opti, self.X, self.S, self.A, self.Sp, self.Sm = opti, X, S, A, Sp, Sm
        self._stages = self.model.rk4_stages(h)

    def warm_start_from(self, states: np.ndarray) -> None:
        """Start IPOPT at MuJoCo states [n_steps + 1, 12] at the agent steps, subsampled at the intervals'
        ends, the torques of eq. 1 between them (:meth:`FreeFloatingModel.inverse_torque`) and, within each
        interval, the explicit RK4 steps from its start with that torque (stage states and accelerations)."""
        N, sub = self.config.n_intervals, self.config.substeps
        stride = (len(states) - 1) // N
        nodes = np.asarray(states)[::stride][: N + 1]
        taus = np.array([self.model.inverse_torque(nodes[k], nodes[k + 1], self.dt) for k in range(N)])
        X, S, A = [nodes[0]], [], []
        for k in range(N):
            x = nodes[k]
            for i in range(sub):
                x_next, st, a = (np.array(v) for v in self._stages(x, taus[k]))
                S.append(st[:, 1:])
                A.append(a)
                x = nodes[k + 1] if i == sub - 1 else x_next.ravel()
                X.append(x)
        self.opti.set_initial(self.X, np.array(X).T)
        self.opti.set_initial(self.S, np.hstack(S))
        self.opti.set_initial(self.A, np.hstack(A))
        self.opti.set_initial(self.Sp, np.maximum(taus, 0).T)
        self.opti.set_initial(self.Sm, np.maximum(-taus, 0).T)

    def solve(self, warm_start: str = "") -> OCPSolution:
        """One IPOPT solve from the current initial guess (its failure is a solution with ``converged=False``)."""
        start, cpu = time.perf_counter(), time.process_time()
        try:
            sol = self.opti.solve()
            value, stats = sol.value, sol.stats()
        except RuntimeError:
            value, stats = self.opti.debug.value, self.opti.stats()
        elapsed, cpu = time.perf_counter() - start, time.process_time() - cpu
        tau = (np.atleast_2d(value(self.Sp)) - np.atleast_2d(value(self.Sm))).reshape(N_U, -1).T
        states = np.atleast_2d(value(self.X)).reshape(N_X, -1).T[:: self.config.substeps]
        status = str(stats.get("return_status", "unknown"))
        return OCPSolution(torques=tau, states=states, objective=float(np.abs(tau).sum() * self.dt), status=status,
                           converged=status in CONVERGED, iterations=int(stats.get("iter_count", -1)),
                           solve_time=elapsed, cpu_time=cpu, warm_start=warm_start)


@dataclass(frozen=True)
class LimitResult:
    """A task's limit, measured in MuJoCo.

    Attributes:
        solution: the kept IPOPT solution; tried: every warm start's (objective, status, solve time, iterations).
        replay: its MuJoCo replay; drift: replay torque / OCP objective − 1 (the torque is replayed as
            solved, so this is the torque's bookkeeping alone); state_drift: the largest |q̃| difference
            [m, rad] between MuJoCo's states and the OCP's at the nodes (the model's and the substeps' error).
        warm_torques: MuJoCo's ``episode_torque`` of each warm-start policy (name → N·m·s), e.g. pinv's.
    """

    solution: OCPSolution
    tried: dict[str, dict[str, Any]]
    replay: ReplayResult
    drift: float
    state_drift: float
    warm_torques: dict[str, float]

    def summary(self) -> dict[str, Any]:
        s = self.solution
        return {"objective": s.objective, "status": s.status, "warm_start": s.warm_start,
                "solve_time": s.solve_time, "cpu_time": s.cpu_time, "iterations": s.iterations, "tried": self.tried,
                "replay": self.replay.as_dict(), "drift": self.drift, "state_drift": self.state_drift,
                "warm_torques": self.warm_torques}


def solve_task(env: gym.Env, options: dict[str, Any], config: LimitConfig) -> LimitResult:
    """The limit of the task ``options`` (``env.replay_options()`` form) on ``env``: every warm start
    solved, the best converged solution (the best unconverged one if none converged) replayed in MuJoCo."""
    from policies import make_policy

    trajectories, warm_torques = {}, {}
    for name in config.warm_starts:
        states, info = record_policy(env, make_policy(name), options)
        trajectories[name] = states
        warm_torques[name] = float(info["episode_torque"])
    env.reset(options=options)
    ocp = LimitOCP(env, config)
    solutions = []
    for name, states in trajectories.items():
        ocp.warm_start_from(states)
        solutions.append(ocp.solve(name))
    tried = {s.warm_start: {"objective": s.objective, "status": s.status, "solve_time": s.solve_time,
                            "cpu_time": s.cpu_time, "iterations": s.iterations} for s in solutions}
    best = min(solutions, key=lambda s: (not s.converged, s.objective))
    replay = replay_torques(env, best.torques, options)
    n = len(replay.states)
    state_drift = float(np.abs(replay.states[:, :N_Q] - best.states[:n, :N_Q]).max())
    return LimitResult(solution=best, tried=tried, replay=replay, drift=replay.episode_torque / best.objective - 1.0,
                       state_drift=state_drift, warm_torques=warm_torques)
