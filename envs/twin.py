"""A batched, differentiable torch twin of ``SpaceManipulator-v0``'s closed loop.

MuJoCo is the truth; this is a tool. It runs B tasks at once in float64 and lets autograd
(or ``torch.func``) differentiate an episode's torque with respect to the actions, so that
the optimal-control solver and the learned policy's twin-gradient stage can work on
thousands of tasks. A test keeps it within 1e-3 of the env's ``episode_torque``.

**Ideal tracking.** The env's computed-torque loop (eqs. 24–29) tracks q_d to about 0.1 mm,
so the twin assumes it does so exactly: the joints follow q_d, the base follows momentum
conservation (q̇0 = F q̇, eq. 16), and the torque of each control tick is

    τ = H*(q) q̈_d + c*(q, q̇_d)                                  (eq. 24 with u = q̈_d)

with everything else as in the env: the ν ramp within an agent step, v_d = ṗ_ref + K_e(p_ref − p),
q̇_d's target w = J*⁺(v_d − J*ν) + ν (eq. 22) with the env's damped J*⁺, q̈_d = (w − q̇_d)/Δt_c,
q_d the exact integral of the piecewise-linear q̇_d, and the success and divergence rules.

**Closed-form planar dynamics.** With zero linear momentum the system's centre of mass c is
fixed, and every point of the robot is c + Σ_k V_k u_k(θ_k), a sum over the four bodies
(base, links 1–3) of constant lengths V_k [m] along the unit vectors u_k of their absolute
angles θ = P q̄, q̄ = (q0, q1, q2, q3), P lower-triangular ones. The kinetic energy is then

    T = ½ θ̇ᵀ K(θ) θ̇,   K_kl = D_kl cos(θ_k − θ_l) + I_k δ_kl,   D = Σ_b m_b V_b V_bᵀ,

so M̄ = Pᵀ K P [4×4] is the inertia in q̄. Angular momentum zero gives q̇0 = F q̇ with
F = −M̄_0q / M̄_00, the reduced inertia is H* = M̄_qq − M̄_0qᵀ M̄_0q / M̄_00, and (zero-momentum
Routh reduction) τ = H* q̈ + Ȳᵀ Pᵀ C_θ with Ȳ = [F; I], C_θ,k = Σ_l D_kl sin(θ_k − θ_l) θ̇_l².
The hand's Jacobian is J* = Σ_k W_k u_k^⊥ (P Ȳ)_k. Every constant comes from the compiled MJCF
through :func:`envs.dynamics.robot_parameters`; :func:`chain_terms` is tested against
``envs.dynamics.FreeFloatingDynamics`` at random states.

Shapes: a leading batch dimension B on every state tensor; angles [rad], lengths [m], time [s].
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any, Callable

import mujoco
import numpy as np
import torch

from envs.dynamics import SINGULAR_DAMPING, SINGULAR_SIGMA, RobotParameters, robot_parameters, validate_model

Tensor = torch.Tensor


# ----------------------------------------------------------------------------- robot
@dataclass(frozen=True)
class ChainConstants:
    """The planar chain's constants in the barycentric form above (float64 tensors).

    Attributes:
        D: [4×4] Σ_b m_b V_bk V_bl [kg·m²], bodies' lengths about the system's centre of mass.
        inertia: [4] I_k [kg·m²] about each body's centre of mass.
        W: [4] hand lengths about the system's centre of mass [m]: hand = c + Σ_k W_k u_k.
        com_lengths: [4] centre of mass about the base's centre of mass [m]: c = base + Σ_k b̄_k u_k.
        total_mass: [kg].
    """

    D: Tensor
    inertia: Tensor
    W: Tensor
    com_lengths: Tensor
    total_mass: float

    @classmethod
    def from_parameters(cls, params: RobotParameters, dtype: torch.dtype = torch.float64) -> "ChainConstants":
        a = params.mount_offset
        l1, l2, l3 = params.link_lengths.tolist()
        c1, c2, c3 = params.com_offsets.tolist()
        # Rows: base, link 1–3 centres of mass, hand; columns: lengths along u_0 … u_3.
        B = np.array([[0.0, 0.0, 0.0, 0.0],
                      [a, c1, 0.0, 0.0],
                      [a, l1, c2, 0.0],
                      [a, l1, l2, c3],
                      [a, l1, l2, l3]])
        m = params.masses
        com = m @ B[:4] / m.sum()
        V = B[:4] - com
        D = (V.T * m) @ V
        as_t = lambda x: torch.as_tensor(np.asarray(x, dtype=float), dtype=dtype)  # noqa: E731
        return cls(D=as_t(D), inertia=as_t(params.inertias_zz), W=as_t(B[4] - com), com_lengths=as_t(com),
                   total_mass=float(m.sum()))

    @classmethod
    def from_model(cls, model: mujoco.MjModel, dtype: torch.dtype = torch.float64) -> "ChainConstants":
        """Read and check the compiled model: the twin supports rods along their bodies' x axes."""
        validate_model(model)
        bodies = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in ("base", "link1", "link2", "link3")]
        hand = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "hand")
        off_axis = [model.body_pos[b][1] for b in bodies[1:]] + [model.body_ipos[b][1] for b in bodies]
        off_axis += [model.site_pos[hand][1], *model.body_ipos[bodies[0]][:1]]
        if not np.allclose(off_axis, 0.0, atol=1e-12):
            raise ValueError("the twin supports links whose joints, centres of mass and hand lie on the body x "
                             "axes, with the base's centre of mass at its frame origin")
        return cls.from_parameters(robot_parameters(model), dtype)


@dataclass
class ChainTerms:
    """Reduced free-floating quantities of B states (twin of ``envs.dynamics.FreeFloatingTerms``).

    Attributes:
        J: [B×2×3] generalized Jacobian J* (inertial frame for :func:`chain_terms` with q0).
        H: [B×3×3] generalized inertia H* [kg·m²].
        c: [B×3] reduced bias c* [N·m] (None when q̇ is None).
        F: [B×3] attitude row, q̇0 = F q̇ (eq. 16).
        hand: [B×2] hand position relative to the system's centre of mass [m].
    """

    J: Tensor
    H: Tensor
    c: Tensor | None
    F: Tensor
    hand: Tensor


def _chain(const: "_Floats", q1: Tensor, q2: Tensor, q3: Tensor, w: tuple[Tensor, Tensor, Tensor] | None = None
           ) -> tuple[tuple, tuple, tuple | None, tuple, tuple]:
    """The closed forms of the module docstring on [B] tensors, one per scalar, in the base frame.

    Written entry by entry (structure of arrays), so that ``torch.compile`` fuses a tick into one
    loop over the batch. Returns (J [6, row-major], H [9], c [3] or None, F [3], hand [2]).
    """
    D, I, W = const.D, const.inertia, const.W
    theta = (None, q1, q1 + q2, q1 + q2 + q3)  # absolute angles of links 1–3; the base's is 0
    cs = (1.0, *(torch.cos(t) for t in theta[1:]))
    sn = (0.0, *(torch.sin(t) for t in theta[1:]))

    def cos_d(a: int, b: int):  # cos(θ_a − θ_b)
        return cs[b] if a == 0 else cs[a] if b == 0 else cs[a] * cs[b] + sn[a] * sn[b]

    def sin_d(a: int, b: int):  # sin(θ_a − θ_b)
        return -sn[b] if a == 0 else sn[a] if b == 0 else sn[a] * cs[b] - cs[a] * sn[b]

    K = [[D[a][a] + I[a] if a == b else D[a][b] * cos_d(a, b) for b in range(4)] for a in range(4)]
    # M̄ = Pᵀ K P: M̄_ij = Σ_{a ≥ i} Σ_{b ≥ j} K_ab (θ_a moves with q̄_i for a ≥ i)
    R = [[sum(K[a][b] for b in range(j, 4)) for j in range(4)] for a in range(4)]
    M = [[sum(R[a][j] for a in range(i, 4)) for j in range(4)] for i in range(4)]
    g = [M[0][j] / M[0][0] for j in range(1, 4)]
    F = tuple(-x for x in g)  # eq. 16: q̇0 = F q̇ keeps the angular momentum zero
    H = tuple(M[i][j] - M[0][i] * g[j - 1] for i in range(1, 4) for j in range(1, 4))  # H* = M̄_qq − M̄_0qᵀM̄_0q/M̄_00
    hand = (sum(W[a] * cs[a] for a in range(4)), sum(W[a] * sn[a] for a in range(4)))
    # ∂hand/∂θ_a = W_a u_a^⊥; suffix sums give (P Ȳ): θ̇_a per q̇_j is F_j + [a ≥ j]
    Ax = [sum(-W[a] * sn[a] for a in range(i, 4)) for i in range(4)]
    Ay = [sum(W[a] * cs[a] for a in range(i, 4)) for i in range(4)]
    J = (*(Ax[0] * F[j] + Ax[j + 1] for j in range(3)), *(Ay[0] * F[j] + Ay[j + 1] for j in range(3)))
    c = None
    if w is not None:
        base_rate = F[0] * w[0] + F[1] * w[1] + F[2] * w[2]  # q̇0
        rates = (base_rate, base_rate + w[0], base_rate + w[0] + w[1], base_rate + w[0] + w[1] + w[2])  # θ̇
        sq = [r * r for r in rates]
        C = [sum(D[a][b] * sin_d(a, b) * sq[b] for b in range(4) if b != a) for a in range(4)]  # C_θ
        Cs = [sum(C[a] for a in range(i, 4)) for i in range(4)]
        c = tuple(Cs[0] * F[j] + Cs[j + 1] for j in range(3))  # c* = Ȳᵀ Pᵀ C_θ
    return J, H, c, F, hand


@dataclass(frozen=True)
class _Floats:
    """ChainConstants as Python floats (constants of a compiled graph)."""

    D: tuple
    inertia: tuple
    W: tuple

    @classmethod
    def of(cls, const: ChainConstants) -> "_Floats":
        return cls(D=tuple(tuple(r) for r in const.D.tolist()), inertia=tuple(const.inertia.tolist()),
                   W=tuple(const.W.tolist()))


def chain_terms(const: ChainConstants, q: Tensor, q0: Tensor | None = None, qdot: Tensor | None = None) -> ChainTerms:
    """J*, H*, c*, F and the hand at joint angles q [B×3], attitude q0 [B] (None: the base frame)
    and joint rates qdot [B×3] (None: no c*)."""
    J, H, c, F, hand = _chain(_Floats.of(const), *q.unbind(1), None if qdot is None else tuple(qdot.unbind(1)))
    J, hand = torch.stack(J, 1).reshape(-1, 2, 3), torch.stack(hand, 1)
    if q0 is not None:
        J, hand = rotate(torch.cos(q0), torch.sin(q0), J), rotate(torch.cos(q0), torch.sin(q0), hand)
    return ChainTerms(J=J, H=torch.stack(H, 1).reshape(-1, 3, 3), c=None if c is None else torch.stack(c, 1),
                      F=torch.stack(F, 1), hand=hand)


def damped_pinv(J: Tensor) -> Tensor:
    """J*⁺ [B×3×2] exactly as ``FreeFloatingTerms.pinv``: damped only below σ_min = SINGULAR_SIGMA."""
    rows = _damped_pinv(*J.reshape(-1, 6).unbind(1))
    return torch.stack(rows, 1).reshape(-1, 3, 2)


def _damped_pinv(j00, j01, j02, j10, j11, j12) -> tuple[Tensor, ...]:
    """J*ᵀ(J*J*ᵀ + μ²I)⁻¹ entry by entry, [3×2] row-major; μ² = (1 − σ²/σ₀²)·μ₀² below σ₀."""
    a = j00 * j00 + j01 * j01 + j02 * j02
    b = j00 * j10 + j01 * j11 + j02 * j12
    c = j10 * j10 + j11 * j11 + j12 * j12
    det = a * c - b * b
    top = 0.5 * (a + c) + torch.sqrt(0.25 * (a - c) ** 2 + b * b)  # largest eigenvalue of J*J*ᵀ
    sigma2 = det / top  # smallest, σ_min², without cancellation
    mu2 = torch.clamp(1.0 - torch.clamp(sigma2, min=0.0) / SINGULAR_SIGMA**2, min=0.0) * SINGULAR_DAMPING**2
    a, c = a + mu2, c + mu2
    det = a * c - b * b
    ia, ib, ic = c / det, -b / det, a / det
    return (j00 * ia + j10 * ib, j00 * ib + j10 * ic, j01 * ia + j11 * ib, j01 * ib + j11 * ic,
            j02 * ia + j12 * ib, j02 * ib + j12 * ic)


def null_vector(J: Tensor) -> Tensor:
    """Unit null vector n [B×3] of J*, oriented as row₁ × row₂ (as ``SpaceManipulatorEnv.null_vector``)."""
    n = torch.linalg.cross(J[:, 0], J[:, 1], dim=1)
    return n / torch.clamp(torch.linalg.vector_norm(n, dim=1, keepdim=True), min=1e-12)


def rotate(R_cos: Tensor, R_sin: Tensor, v: Tensor) -> Tensor:
    """R(q0) v for planar vectors v [B×2×…], R given by cos, sin [B]."""
    shape = (-1,) + (1,) * (v.dim() - 2)
    c, s = R_cos.view(shape), R_sin.view(shape)
    return torch.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]], dim=1)


# ----------------------------------------------------------------------- closed loop
@dataclass(frozen=True)
class TwinSettings:
    """The env settings the closed loop uses (``SpaceManipulatorEnv`` constructor arguments).

    Times in s, ν_max in rad/s per unit action, K_e in 1/s, errors in m.
    """

    duration: float = 10.0
    agent_dt: float = 0.1
    control_dt: float = 0.005
    nu_max: float = 1.0
    k_e: float = 5.0
    reach_margin: float = 0.5
    divergence_error: float = 0.5
    success_final_error: float = 0.01
    success_max_error: float = 0.05
    torque_weight: float = 1.0
    tracking_weight: float = 0.1
    failure_penalty: float = 20.0

    @property
    def n_steps(self) -> int:
        """Agent steps per episode."""
        return int(round(self.duration / self.agent_dt))

    @property
    def n_ticks(self) -> int:
        """Control ticks per agent step."""
        return int(round(self.agent_dt / self.control_dt))

    def with_tick(self, control_dt: float) -> "TwinSettings":
        """These settings with a control tick of about ``control_dt`` [s] that divides the agent
        step (at least one tick per step); e.g. 0.05 gives the solver's and planner's coarse twin."""
        return replace(self, control_dt=self.agent_dt / max(1, int(round(self.agent_dt / control_dt))))

    @classmethod
    def from_env(cls, env: Any) -> "TwinSettings":
        """The settings of a ``SpaceManipulatorEnv`` (any wrapper)."""
        base = getattr(env, "unwrapped", env)
        return cls(**{f.name: float(getattr(base, f.name)) for f in fields(cls)})


@dataclass
class TwinTasks:
    """B tasks: the start configuration and the line the hand follows.

    Attributes:
        q_start: [B×3] initial joint angles [rad].
        start: [B×2] initial hand position [m], inertial frame.
        target: [B×2] target [m], inertial frame.
        com: [B×2] the system's centre of mass [m] (fixed: momentum is zero).
    """

    q_start: Tensor
    start: Tensor
    target: Tensor
    com: Tensor

    @property
    def size(self) -> int:
        return self.start.shape[0]

    @property
    def delta(self) -> Tensor:
        """target − start [B×2, m]."""
        return self.target - self.start

    def index(self, idx: Any) -> "TwinTasks":
        """A sub-batch (or a repeat, with an index tensor)."""
        return TwinTasks(*(getattr(self, f.name)[idx] for f in fields(self)))

    @staticmethod
    def cat(parts: list["TwinTasks"]) -> "TwinTasks":
        return TwinTasks(*(torch.cat([getattr(p, f.name) for p in parts]) for f in fields(TwinTasks)))


@dataclass
class TwinState:
    """B closed loops at the start of an agent step (ideal tracking: q = q_d, q̇ = q̇_d).

    Attributes:
        q, qdot: [B×3] joint angles [rad] and rates [rad/s].
        q0: [B] base attitude [rad].
        nu: [B×3] the previous action's ν [rad/s] (the ramp's starting point).
        step: [B] int64, agent steps taken (rows may be at different steps).
        torque: [B] ∫Σ|τ|dt so far [N·m·s].
        max_error: [B] largest hand error so far [m].
        alive: [B] bool, not diverged.
        terms: the chain terms at (q, q̇) in the base frame (cached for the next tick).
    """

    q: Tensor
    qdot: Tensor
    q0: Tensor
    nu: Tensor
    step: Tensor
    torque: Tensor
    max_error: Tensor
    alive: Tensor
    terms: ChainTerms

    def index(self, idx: Any) -> "TwinState":
        """A sub-batch (or a repeat, with an index tensor)."""
        terms = ChainTerms(*(getattr(self.terms, f.name)[idx] for f in fields(ChainTerms)))
        return TwinState(**{f.name: getattr(self, f.name)[idx] for f in fields(self) if f.name != "terms"},
                         terms=terms)

    @staticmethod
    def cat(parts: list["TwinState"]) -> "TwinState":
        terms = ChainTerms(*(torch.cat([getattr(p.terms, f.name) for p in parts]) for f in fields(ChainTerms)))
        return TwinState(**{f.name: torch.cat([getattr(p, f.name) for p in parts]) for f in fields(TwinState)
                            if f.name != "terms"}, terms=terms)

    def where(self, mask: Tensor, other: "TwinState") -> "TwinState":
        """Rows of ``self`` where ``mask`` [B] is true, else of ``other``."""
        def pick(x: Tensor, y: Tensor) -> Tensor:
            return torch.where(mask.view(-1, *([1] * (x.dim() - 1))), x, y)

        terms = ChainTerms(*(pick(getattr(self.terms, f.name), getattr(other.terms, f.name))
                             for f in fields(ChainTerms)))
        return TwinState(**{f.name: pick(getattr(self, f.name), getattr(other, f.name)) for f in fields(self)
                            if f.name != "terms"}, terms=terms)


@dataclass
class StepResult:
    """What one agent step did, per task ([B] tensors).

    Attributes:
        torque: ∫Σ|τ|dt over the step [N·m·s] (the env's ``info["torque_integral"]``).
        smooth_torque: ∫Σ√(τ² + ε²)dt [N·m·s], a differentiable stand-in for the optimizer.
        max_error: largest hand error over the step's ticks [m].
        error: hand error at the step's end [m].
        tau: [B×3] the last tick's torque [N·m].
    """

    torque: Tensor
    smooth_torque: Tensor
    max_error: Tensor
    error: Tensor
    tau: Tensor


def min_jerk(t: Tensor | float, duration: float) -> tuple[Tensor, Tensor]:
    """s(τ) and ds/dt of ``envs.tasks.MinimumJerkProfile`` at time t (held at 1 past T)."""
    tau = torch.clamp(torch.as_tensor(t, dtype=torch.float64) / duration, 0.0, 1.0)
    s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
    ds = 30.0 * tau**2 * (1.0 - tau) ** 2 / duration
    return s, ds


@dataclass
class Outcome:
    """An episode's end, per task ([B] tensors; torques [N·m·s], errors [m]).

    ``torque`` is the env's ``episode_torque``; ``smooth_torque`` its differentiable stand-in.
    """

    torque: Tensor
    smooth_torque: Tensor
    final_error: Tensor
    max_error: Tensor
    diverged: Tensor
    success: Tensor
    state: TwinState


#: Layout of the packed loop state: q, q̇, q0, J*_b, H*, c*, F, hand_b, alive, max error, and the
#: step's torque, smooth torque and largest error.
_SIZES = (3, 3, 1, 6, 9, 3, 3, 2, 1, 1, 1, 1, 1)
_ALIVE = sum(_SIZES[:8])
PACKED = sum(_SIZES)


def _unpack(loop: Tensor) -> tuple[Tensor, ...]:
    parts = [p.T for p in torch.split(loop, _SIZES, dim=0)]
    q, qdot, q0, J, H, c, F, hand, alive, max_error, torque, smooth, step_max = parts
    return (q, qdot, q0[:, 0], J.reshape(-1, 2, 3), H.reshape(-1, 3, 3), c, F, hand, alive[:, 0], max_error[:, 0],
            torque[:, 0], smooth[:, 0], step_max[:, 0])


class Twin:
    """Batched float64 twin of ``SpaceManipulator-v0``'s closed loop (see the module docstring).

    Args:
        model: the compiled MJCF (default: the env's bundled one); every robot parameter is read from it.
        settings: the env settings (default: the env's defaults); :meth:`TwinSettings.from_env` copies an env's.
        compile: run each agent step through ``torch.compile`` (about 10× faster per tick, at a
            one-off compile of 0.5–1 min per batch size).
        smooth_eps: ε [N·m] of the smooth |τ| ≈ √(τ² + ε²) − ε used by ``smooth_torque``.
    """

    def __init__(self, model: mujoco.MjModel | None = None, settings: TwinSettings | None = None,
                 compile: bool = False, smooth_eps: float = 0.05) -> None:
        if model is None:
            from envs.space_manipulator import DEFAULT_XML

            model = mujoco.MjModel.from_xml_path(DEFAULT_XML)
        self.model = model
        self.params = robot_parameters(model)
        self.const = ChainConstants.from_model(model)
        self._floats = _Floats.of(self.const)
        self.mount = np.array(model.body_pos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "link1"), :2])
        self.settings = settings or TwinSettings()
        self.smooth_eps = float(smooth_eps)
        self._tick = torch.compile(self._tick_kernel, dynamic=False) if compile else self._tick_kernel

    @classmethod
    def from_env(cls, env: Any, **kwargs: Any) -> "Twin":
        """A twin of an env instance: its model and its settings."""
        base = getattr(env, "unwrapped", env)
        return cls(base.model, TwinSettings.from_env(base), **kwargs)

    # ------------------------------------------------------------------ tasks, state
    def tasks(self, q_start: np.ndarray | Tensor, target: np.ndarray | Tensor) -> TwinTasks:
        """Tasks from start configurations [B×3] and targets [B×2] (base at the origin, attitude 0)."""
        q_start = torch.as_tensor(np.asarray(q_start, dtype=float), dtype=torch.float64).reshape(-1, 3)
        cos, sin = self._body_axes(q_start, torch.zeros(len(q_start), dtype=torch.float64))
        com = torch.stack([(self.const.com_lengths * cos).sum(1), (self.const.com_lengths * sin).sum(1)], dim=1)
        start = com + torch.stack([(self.const.W * cos).sum(1), (self.const.W * sin).sum(1)], dim=1)
        target = torch.as_tensor(np.asarray(target, dtype=float), dtype=torch.float64).reshape(-1, 2)
        return TwinTasks(q_start=q_start, start=start, target=target, com=com)

    def tasks_from_seeds(self, seeds: list[int | None], task: str = "random") -> TwinTasks:
        """The env's own task draws: ``reset(seed=s)`` of ``task="random"`` (None: the reference task)."""
        from gymnasium.utils import seeding

        from envs.tasks import reference_task, sample_random_task

        q, disp = [], []
        for seed in seeds:
            if seed is None or task == "reference":
                drawn = reference_task(self.mount, self.params.link_lengths)
            else:
                rng, _ = seeding.np_random(int(seed))
                drawn = sample_random_task(rng, self.mount, self.params.link_lengths, self.settings.reach_margin)
            q.append(drawn.q0)
            disp.append(drawn.displacement)
        tasks = self.tasks(np.array(q), np.zeros((len(q), 2)))
        tasks.target = tasks.start + torch.as_tensor(np.array(disp), dtype=torch.float64)
        return tasks

    def _body_axes(self, q: Tensor, q0: Tensor) -> tuple[Tensor, Tensor]:
        theta = torch.cumsum(torch.cat([q0[:, None], q], dim=1), dim=1)
        return torch.cos(theta), torch.sin(theta)

    def reset(self, tasks: TwinTasks) -> TwinState:
        """The loops at rest at the tasks' start (as ``env.reset``)."""
        B = tasks.size
        zeros = torch.zeros(B, dtype=torch.float64)
        q = tasks.q_start.clone()
        qdot = torch.zeros_like(q)
        return TwinState(q=q, qdot=qdot, q0=zeros.clone(), nu=torch.zeros_like(q),
                         step=torch.zeros(B, dtype=torch.int64), torque=zeros.clone(), max_error=zeros.clone(),
                         alive=torch.ones(B, dtype=torch.bool), terms=chain_terms(self.const, q, None, qdot))

    def state_from_env(self, env: Any) -> tuple[TwinState, TwinTasks]:
        """The twin of a MuJoCo env's current closed loop, mid-episode too (B = 1).

        Takes the controller's q_d, q̇_d and previous ν, MuJoCo's base attitude and the system's
        centre of mass, and the episode's torque and largest error so far.
        """
        base = getattr(env, "unwrapped", env)
        as_t = lambda x: torch.as_tensor(np.asarray(x, dtype=float), dtype=torch.float64)[None]  # noqa: E731
        scalar = lambda x: torch.tensor([float(x)], dtype=torch.float64)  # noqa: E731
        com = base.data.subtree_com[base.dynamics.body_ids[0], :2]
        tasks = TwinTasks(q_start=as_t(base.task.q0), start=as_t(base.task.start), target=as_t(base.task.target),
                          com=as_t(com))
        q, qdot = as_t(base.controller.q_d), as_t(base.controller.qdot_d)
        state = TwinState(q=q, qdot=qdot, q0=scalar(base.data.qpos[2]), nu=as_t(base.nu_prev),
                          step=torch.tensor([int(base.step_count)]), torque=scalar(base.episode_torque),
                          max_error=scalar(base.max_hand_error), alive=torch.ones(1, dtype=torch.bool),
                          terms=chain_terms(self.const, q, None, qdot))
        return state, tasks

    # ---------------------------------------------------------------------- queries
    def null_vector(self, state: TwinState) -> Tensor:
        """Unit null vector n [B×3] of J* (base-rotation invariant, so the base frame's)."""
        return null_vector(state.terms.J)

    def hand(self, state: TwinState, tasks: TwinTasks) -> Tensor:
        """Hand position [B×2, m], inertial frame."""
        return tasks.com + rotate(torch.cos(state.q0), torch.sin(state.q0), state.terms.hand)

    def jacobian(self, state: TwinState) -> Tensor:
        """J* [B×2×3], inertial frame."""
        return rotate(torch.cos(state.q0), torch.sin(state.q0), state.terms.J)

    def time(self, state: TwinState) -> Tensor:
        """t [B, s] at the start of each row's agent step."""
        return state.step.to(torch.float64) * self.settings.agent_dt

    def reference(self, state: TwinState, tasks: TwinTasks) -> tuple[Tensor, Tensor]:
        """p_ref [B×2] and ṗ_ref [B×2] at the start of each row's agent step."""
        s, ds = min_jerk(self.time(state), self.settings.duration)
        return tasks.start + tasks.delta * s[:, None], tasks.delta * ds[:, None]

    def desired_hand_velocity(self, state: TwinState, tasks: TwinTasks) -> Tensor:
        """v_d = ṗ_ref + K_e (p_ref − p) [B×2, m/s] at the step's start."""
        p_ref, v_ref = self.reference(state, tasks)
        return v_ref + self.settings.k_e * (p_ref - self.hand(state, tasks))

    def hand_error(self, state: TwinState, tasks: TwinTasks) -> Tensor:
        """‖p_ref − p‖ [B, m]."""
        return torch.linalg.vector_norm(self.reference(state, tasks)[0] - self.hand(state, tasks), dim=1)

    def done(self, state: TwinState) -> Tensor:
        """[B] bool: the row's episode has ended (time up or diverged)."""
        return (state.step >= self.settings.n_steps) | ~state.alive

    # ------------------------------------------------------------------------- step
    def step(self, state: TwinState, tasks: TwinTasks, action: Tensor) -> tuple[TwinState, StepResult]:
        """One agent step with env actions [B×3] (ν/ν_max, clipped to [−1, 1] as the env does).

        Rows whose episode has ended (:meth:`done`) keep their state and add nothing.
        """
        cfg = self.settings
        active = ~self.done(state)
        nu_new = cfg.nu_max * torch.clamp(action.to(torch.float64), -1.0, 1.0)
        T = state.terms
        zeros = torch.zeros_like(state.q0)[:, None]
        # One packed [PACKED×B] tensor through the ticks: a compiled call's cost grows with its
        # inputs, and each quantity contiguous over the batch lets the compiled tick vectorize.
        loop = torch.cat([state.q, state.qdot, state.q0[:, None], T.J.reshape(-1, 6), T.H.reshape(-1, 9), T.c, T.F,
                          T.hand, active[:, None].to(torch.float64), state.max_error[:, None], zeros, zeros,
                          zeros], dim=1).T.contiguous()
        task = torch.cat([tasks.start, tasks.delta, tasks.com], dim=1).T.contiguous()
        nus = torch.cat([state.nu, nu_new], dim=1).T.contiguous()
        first = torch.clamp(state.step, max=cfg.n_steps - 1) * cfg.n_ticks
        for tick in range(1, cfg.n_ticks + 1):
            loop, out = self._tick(loop, nus, self._ramp[tick], self._profile[first + tick - 1].T,
                                   self._profile[first + tick].T, task)
        q, qdot, q0, J, H, c, F, hand, ok, max_error, torque, smooth, step_max = _unpack(loop)
        error, tau = out[0], out[1:].T
        new = TwinState(q=q, qdot=qdot, q0=q0, nu=nu_new, step=state.step + 1, torque=state.torque + torque,
                        max_error=max_error, alive=ok > 0.5, terms=ChainTerms(J=J, H=H, c=c, F=F, hand=hand))
        new = new.where(active, state)
        return new, StepResult(torque=torque, smooth_torque=smooth, max_error=step_max, error=error, tau=tau)

    @property
    def _profile(self) -> Tensor:
        """[n_steps·n_ticks + 1 × 2] (s, ds/dt) of the minimum-jerk profile at every tick's start."""
        if getattr(self, "_profile_cache", None) is None:
            cfg = self.settings
            ticks = torch.arange(cfg.n_steps * cfg.n_ticks + 1, dtype=torch.float64)
            # t on the env's grid: agent steps exact, ticks accumulated within a step
            t = (torch.div(ticks, cfg.n_ticks, rounding_mode="floor") * cfg.agent_dt
                 + (ticks % cfg.n_ticks) * cfg.control_dt)
            self._profile_cache = torch.stack(min_jerk(t, cfg.duration), dim=1)
            self._ramp_cache = torch.arange(cfg.n_ticks + 1, dtype=torch.float64) / cfg.n_ticks
        return self._profile_cache

    @property
    def _ramp(self) -> Tensor:
        self._profile  # noqa: B018  (fills both caches)
        return self._ramp_cache

    def _tick_kernel(self, loop: Tensor, nus: Tensor, frac: Tensor, prof: Tensor, prof_next: Tensor,
                     task: Tensor) -> tuple[Tensor, Tensor]:
        """One control tick on packed tensors (for ``torch.compile``); see the module docstring.

        loop: [PACKED×B] the loop state (:func:`_unpack`); nus: [6×B] the previous and the new ν;
        frac: the ramp's fraction at this tick's end; prof, prof_next: [2×B] (s, ds/dt) of the
        reference at the tick's start and end; task: [6×B] start, target − start, centre of mass.
        Returns the new loop state and [4×B] (hand error at the tick's end [m], τ [N·m]). Every
        quantity is a row, contiguous over the batch.
        """
        cfg = self.settings
        dt, k_e, eps = cfg.control_dt, cfg.k_e, self.smooth_eps
        cols = loop.unbind(0)
        q, qd, q0, Jb, H, c, F, hb = (cols[0:3], cols[3:6], cols[6], cols[7:13], cols[13:22], cols[22:25],
                                      cols[25:28], cols[28:30])
        live, max_error, torque, smooth, step_max = cols[30] > 0.5, cols[31], cols[32], cols[33], cols[34]
        nu_prev, nu_next = nus[:3].unbind(0), nus[3:].unbind(0)
        sx, sy, dx, dy, cx, cy = task.unbind(0)
        s, ds, s_next = prof[0], prof[1], prof_next[0]
        cos0, sin0 = torch.cos(q0), torch.sin(q0)
        nu = [a + (b - a) * frac for a, b in zip(nu_prev, nu_next)]  # ν ramps from the previous action
        J = (*(cos0 * Jb[j] - sin0 * Jb[3 + j] for j in range(3)),
             *(sin0 * Jb[j] + cos0 * Jb[3 + j] for j in range(3)))  # J* in the inertial frame
        hx, hy = cx + cos0 * hb[0] - sin0 * hb[1], cy + sin0 * hb[0] + cos0 * hb[1]
        vdx = dx * ds + k_e * (sx + dx * s - hx)  # v_d = ṗ_ref + K_e (p_ref − p)
        vdy = dy * ds + k_e * (sy + dy * s - hy)
        ex = vdx - (J[0] * nu[0] + J[1] * nu[1] + J[2] * nu[2])
        ey = vdy - (J[3] * nu[0] + J[4] * nu[1] + J[5] * nu[2])
        P = _damped_pinv(*J)
        w = [P[2 * i] * ex + P[2 * i + 1] * ey + nu[i] for i in range(3)]  # eq. 22: w = J*⁺(v_d − J*ν) + ν
        qdd = [(w[i] - qd[i]) / dt for i in range(3)]
        tau = [H[3 * i] * qdd[0] + H[3 * i + 1] * qdd[1] + H[3 * i + 2] * qdd[2] + c[i] for i in range(3)]  # eq. 24
        torque = torque + torch.where(live, (tau[0].abs() + tau[1].abs() + tau[2].abs()) * dt, 0.0)
        soft = sum(torch.sqrt(t * t + eps * eps) for t in tau) - 3 * eps
        smooth = smooth + torch.where(live, soft * dt, 0.0)
        q_new = [q[i] + qd[i] * dt + 0.5 * qdd[i] * (dt * dt) for i in range(3)]  # exact integral of q̇_d
        Jb_new, H_new, c_new, F_new, hb_new = _chain(self._floats, *q_new, tuple(w))
        # base attitude from momentum, q̇0 = F q̇ (eq. 16), trapezoidal over the tick
        q0_new = q0 + (0.5 * dt) * (F[0] * qd[0] + F[1] * qd[1] + F[2] * qd[2]
                                    + F_new[0] * w[0] + F_new[1] * w[1] + F_new[2] * w[2])
        cos1, sin1 = torch.cos(q0_new), torch.sin(q0_new)
        hx, hy = cx + cos1 * hb_new[0] - sin1 * hb_new[1], cy + sin1 * hb_new[0] + cos1 * hb_new[1]
        error = torch.sqrt((sx + dx * s_next - hx) ** 2 + (sy + dy * s_next - hy) ** 2)
        ok = live & (error <= cfg.divergence_error) & torch.isfinite(error)
        step_max = torch.where(live, torch.maximum(step_max, error), step_max)
        max_error = torch.where(live, torch.maximum(max_error, error), max_error)
        # a diverged loop keeps its last finite state, so that nothing downstream turns NaN
        state = [torch.where(ok, a, b) for a, b in zip((*q_new, *w, q0_new, *Jb_new, *H_new, *c_new, *F_new, *hb_new),
                                                         cols[:_ALIVE])]
        new = torch.stack([*state, ok.to(loop.dtype), max_error, torque, smooth, step_max], dim=0)
        return new, torch.stack([error, *tau], dim=0)

    # --------------------------------------------------------------------- episodes
    def rollout(self, tasks: TwinTasks, policy: Callable[[TwinState, TwinTasks], Tensor],
                state: TwinState | None = None, on_step: Callable[[TwinState, StepResult], None] | None = None
                ) -> Outcome:
        """Run every row's episode to its end; ``policy(state, tasks)`` gives env actions [B×3]."""
        state = self.reset(tasks) if state is None else state
        smooth = torch.zeros_like(state.torque)
        error = self.hand_error(state, tasks)
        while not bool(self.done(state).all()):
            active = ~self.done(state)
            state, result = self.step(state, tasks, policy(state, tasks))
            smooth = smooth + result.smooth_torque
            error = torch.where(active, result.error, error)
            if on_step is not None:
                on_step(state, result)
        cfg = self.settings
        success = state.alive & (error < cfg.success_final_error) & (state.max_error <= cfg.success_max_error)
        return Outcome(torque=state.torque, smooth_torque=smooth, final_error=error, max_error=state.max_error,
                       diverged=~state.alive, success=success, state=state)

    def null_speed_policy(self, speeds: Tensor) -> Callable[[TwinState, TwinTasks], Tensor]:
        """The replay of null-speed profiles [B×n_steps] (rad/s, one per agent step), as
        ``policies.optimal.NullProfilePolicy`` does: action_k = s_k n(q_k) / ν_max."""
        nu_max = self.settings.nu_max

        def policy(state: TwinState, tasks: TwinTasks) -> Tensor:
            k = torch.clamp(state.step, max=speeds.shape[1] - 1)
            return speeds.gather(1, k[:, None]) * self.null_vector(state) / nu_max

        return policy
