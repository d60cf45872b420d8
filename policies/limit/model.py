"""The OCP's model: the free-floating 6-dof Lagrangian of the MJCF's robot, derived symbolically in CasADi.

Generalized coordinates follow the MJCF (``envs.dynamics``): q̃ = (x_b, y_b, q0, q1, q2, q3) [m, m, rad,
rad, rad, rad], the base's centre of mass and attitude (slide x, slide y, hinge z) and the arm's joints;
the state is x = (q̃, q̃̇) [12]. The robot's constants are read from the compiled MJCF
(``envs.dynamics.robot_parameters``, the ``payload`` body's mass), never typed in.

One derivation, no closed form copied: the bodies' centres of mass are functions of q̃, the kinetic energy
T = ½ Σ_b (m_b ‖ṗ_b‖² + I_b θ̇_b²), the mass matrix M = ∂²T/∂q̃̇² (CasADi's ``hessian``), the bias
h = (∂(M q̃̇)/∂q̃) q̃̇ − ∂T/∂q̃ (Lagrange's equations), and

    M(q̃) q̃̈ + h(q̃, q̃̇) = B τ,   B = [0₃ₓ₃; I₃]                      (eq. 1 on the full 6-dof model)

with no external force, so the base moves by the arm's reaction alone. :func:`rk4_step` is the classic
RK4 step MuJoCo's ``integrator="RK4"`` takes with τ held; ``tests/test_limit.py`` checks q̃̈ against
``mj_forward`` and one step against ``mj_step`` to 1e-10.

CasADi is imported here, lazily from the package: the core project does not need it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import mujoco
import numpy as np

from envs.dynamics import HAND_SITE, payload_mass, robot_parameters, validate_model

N_Q = 6  # generalized coordinates q̃
N_X = 12  # state (q̃, q̃̇)
N_U = 3  # joint torques τ [N·m]


@dataclass(frozen=True)
class ChainParameters:
    """The constants of the symbolic model (SI units), read from a compiled MJCF.

    Attributes:
        masses: [4] kg, base then links 1–3; inertias: [4] kg·m² about each centre of mass (z).
        lengths: [3] m, joint to joint (link 3: joint 3 to the hand); com_offsets: [3] m, joint to CoM.
        mount: m, base CoM to joint 1 along the base x axis; payload: kg, a point mass at the hand.
    """

    masses: tuple[float, ...]
    inertias: tuple[float, ...]
    lengths: tuple[float, ...]
    com_offsets: tuple[float, ...]
    mount: float
    payload: float

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> "ChainParameters":
        """The constants of ``model`` as it is now (its payload body's mass included)."""
        validate_model(model)
        p = robot_parameters(model)
        return cls(tuple(map(float, p.masses)), tuple(map(float, p.inertias_zz)), tuple(map(float, p.link_lengths)),
                   tuple(map(float, p.com_offsets)), float(p.mount_offset), payload_mass(model))


def _unit(angle: Any) -> Any:
    return ca.vertcat(ca.cos(angle), ca.sin(angle))


def kinematics(p: ChainParameters, q: Any) -> tuple[list[Any], list[Any], Any]:
    """Symbolic centres of mass [4 × (2,)], absolute angles [4] and the hand [2] at q̃ [6] (inertial frame)."""
    base, heading = q[0:2], q[2]
    angles = [heading]
    joint = base + p.mount * _unit(heading)
    coms = [base]
    for i in range(3):
        angles.append(angles[-1] + q[3 + i])
        u = _unit(angles[-1])
        coms.append(joint + p.com_offsets[i] * u)
        joint = joint + p.lengths[i] * u
    return coms, angles, joint


class FreeFloatingModel:
    """The symbolic 6-dof model of one robot and its CasADi functions (SX, numeric or symbolic calls).

    Functions (all ``casadi.Function``):
        ``hand(q[6]) → [2]`` the hand [m]; ``mass(q[6]) → [6×6]`` M [kg, kg·m, kg·m²];
        ``bias(q[6], qd[6]) → [6]`` h [N, N·m]; ``qacc(q, qd, tau[3]) → [6]`` q̃̈;
        ``f(x[12], tau[3]) → [12]`` ẋ; ``residual(q, qd, a[6], tau) → [6]`` M a + h − Bτ [N, N·m] in the
        virtual-work form (equal to the Lagrangian's; tests/test_limit.py);
        ``momentum(x[12]) → [3]`` (P_x, P_y [kg·m/s], L_z about the origin
        [kg·m²/s]) from the generalized momenta ∂T/∂(ẋ_b, ẏ_b, q̇0).

    Args:
        params: the constants (:meth:`ChainParameters.from_model`).
    """

    def __init__(self, params: ChainParameters) -> None:
        self.params = params
        q, qd, tau = ca.SX.sym("q", N_Q), ca.SX.sym("qd", N_Q), ca.SX.sym("tau", N_U)
        coms, angles, hand = kinematics(params, q)
        T = 0
        for m, inertia, c, a in zip(params.masses, params.inertias, coms, angles):
            v = ca.jtimes(c, q, qd)
            w = ca.jtimes(a, q, qd)
            T += 0.5 * m * ca.dot(v, v) + 0.5 * inertia * w * w
        if params.payload > 0.0:
            vh = ca.jtimes(hand, q, qd)
            T += 0.5 * params.payload * ca.dot(vh, vh)
        M = ca.hessian(T, qd)[0]
        h = ca.jtimes(ca.mtimes(M, qd), q, qd) - ca.gradient(T, q)  # Lagrange: d/dt ∂T/∂q̇ − ∂T/∂q
        B = ca.vertcat(ca.SX.zeros(3, N_U), ca.SX.eye(N_U))
        qdd = ca.solve(M, ca.mtimes(B, tau) - h)
        x = ca.vertcat(q, qd)
        # The same equations in the virtual-work form, Σ_b J_bᵀ m_b p̈_b + J_θbᵀ I_b θ̈_b = Bτ, with
        # p̈_b = J_b a + (∂(J_b q̃̇)/∂q̃) q̃̇: M a + h without M's products expanded (a smaller Hessian).
        a = ca.SX.sym("a", N_Q)
        residual = -ca.mtimes(B, tau)
        points = list(zip(params.masses, params.inertias, coms, angles))
        if params.payload > 0.0:
            points.append((params.payload, 0.0, hand, angles[-1]))
        for m, inertia, c, th in points:
            J = ca.jacobian(c, q)
            residual += m * ca.mtimes(J.T, ca.mtimes(J, a) + ca.jtimes(ca.jtimes(c, q, qd), q, qd))
            Jt = ca.jacobian(th, q)
            residual += inertia * Jt.T * ca.mtimes(Jt, a)
        self.residual = ca.Function("residual", [q, qd, a, tau], [residual], ["q", "qd", "a", "tau"], ["r"])
        self.hand = ca.Function("hand", [q], [hand], ["q"], ["p"])
        self.mass = ca.Function("mass", [q], [M], ["q"], ["M"])
        self.bias = ca.Function("bias", [q, qd], [h], ["q", "qd"], ["h"])
        self.qacc = ca.Function("qacc", [q, qd, tau], [qdd], ["q", "qd", "tau"], ["qdd"])
        self.f = ca.Function("f", [x, tau], [ca.vertcat(qd, qdd)], ["x", "tau"], ["xdot"])
        pg = ca.gradient(T, qd)  # ∂T/∂q̇0 is the angular momentum about the base's centre of mass
        self.momentum = ca.Function("momentum", [x], [ca.vertcat(pg[0], pg[1], pg[2] + q[0] * pg[1] - q[1] * pg[0])],
                                    ["x"], ["p"])

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> "FreeFloatingModel":
        return cls(ChainParameters.from_model(model))

    def step(self, h: float, substeps: int = 1) -> ca.Function:
        """``step(x[12], tau[3]) → x'[12]``: ``substeps`` RK4 steps of ``h`` [s] each with τ held."""
        x, tau = ca.SX.sym("x", N_X), ca.SX.sym("tau", N_U)
        y = x
        for _ in range(int(substeps)):
            y = rk4_step(self.f, y, tau, h)
        return ca.Function("step", [x, tau], [y], ["x", "tau"], ["x_next"])

    def rk4_stages(self, h: float) -> ca.Function:
        """``stages(x[12], tau[3]) → (x_next[12], states[12 × 4], accelerations[6 × 4])``: one RK4 step of ``h``
        [s] (:func:`rk4_step`) with its four stage states and their accelerations M⁻¹(Bτ − h): the values
        that satisfy the OCP's lifted RK4 constraints (:mod:`policies.limit.ocp`), its warm start."""
        x, tau = ca.SX.sym("x", N_X), ca.SX.sym("tau", N_U)
        states, ks = [], []
        for c in (0.0, 0.5, 0.5, 1.0):
            y = x + c * h * ks[-1] if ks else x
            states.append(y)
            ks.append(self.f(y, tau))
        x_next = x + (h / 6.0) * (ks[0] + 2 * ks[1] + 2 * ks[2] + ks[3])
        acc = ca.horzcat(*[k[N_Q:] for k in ks])
        return ca.Function("stages", [x, tau], [x_next, ca.horzcat(*states), acc], ["x", "tau"],
                           ["x_next", "states", "a"])

    def inverse_torque(self, x0: np.ndarray, x1: np.ndarray, dt: float) -> np.ndarray:
        """The torque [3, N·m] of eq. 1 at the midpoint of x0 → x1 [12] with q̃̈ ≈ Δq̃̇/dt: a warm start."""
        xm = 0.5 * (np.asarray(x0) + np.asarray(x1))
        qdd = (np.asarray(x1)[N_Q:] - np.asarray(x0)[N_Q:]) / dt
        full = np.array(self.mass(xm[:N_Q])) @ qdd + np.array(self.bias(xm[:N_Q], xm[N_Q:])).ravel()
        return full[3:]


def rk4_step(f: ca.Function, x: Any, tau: Any, h: float) -> Any:
    """One classic RK4 step of ẋ = f(x, τ) over ``h`` [s], τ held (MuJoCo's ``mj_RungeKutta`` tableau)."""
    k1 = f(x, tau)
    k2 = f(x + 0.5 * h * k1, tau)
    k3 = f(x + 0.5 * h * k2, tau)
    k4 = f(x + h * k3, tau)
    return x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)


def hand_site(model: mujoco.MjModel) -> int:
    """MuJoCo's id of the hand site."""
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, HAND_SITE)
