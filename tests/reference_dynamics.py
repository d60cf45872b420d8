"""Textbook formulas the tests check the fast paths against (test helpers, not production code).

:class:`MujocoReduction` eliminates the base from MuJoCo's full 6-dof model (``mj_fullM``,
``mj_jacSite``, ``qfrc_bias``) under zero momentum: the reference for the kernel's closed forms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from envs.dynamics import (
    HAND_SITE,
    N_ARM,
    ROBOT_BODIES,
    robot_parameters,
    validate_model,
)
from envs.rules import SINGULAR_DAMPING, SINGULAR_SIGMA


def reduce_free_floating(M: list[list[float]], J: list[list[float]], bias: list[float]) -> tuple:
    """The reduced quantities of the module docstring, on Python floats.

    The one implementation of X, J*, H* and c*: on matrices this small, scalar arithmetic
    costs less than the numpy calls it replaces, and the control tick runs it 2,000 times
    per simulated second.

    Args:
        M: [6×6] full mass matrix, rows as lists (``mj_fullM``).
        J: [2×6] hand Jacobian over all dofs, rows (x, y) (``mj_jacSite``).
        bias: [6] ``qfrc_bias``, Coriolis/centrifugal forces [N, N·m].

    Returns:
        (H_b⁻¹ [3×3], X [3×3], J* [2×3], H* [3×3], c* [3]) as tuples of row tuples.
    """
    M0, M1, M2, M3, M4, M5 = M
    a, b, c, p0, p1, p2 = M0  # H_b = [[a, b, c], [b, e, f], [c, f, g]], H_bm rows (p, q, r)
    e, f, q0, q1, q2 = M1[1:]
    g, r0, r1, r2 = M2[2:]
    # H_b⁻¹ by cofactors (H_b is symmetric positive definite: the base carries mass and inertia)
    A, B, C = e * g - f * f, c * f - b * g, b * f - c * e
    det = a * A + b * B + c * C
    D, E, F = a * g - c * c, b * c - a * f, a * e - b * b
    A, B, C, D, E, F = A / det, B / det, C / det, D / det, E / det, F / det
    # X = H_b⁻¹ H_bm
    x00, x01, x02 = A * p0 + B * q0 + C * r0, A * p1 + B * q1 + C * r1, A * p2 + B * q2 + C * r2
    x10, x11, x12 = B * p0 + D * q0 + E * r0, B * p1 + D * q1 + E * r1, B * p2 + D * q2 + E * r2
    x20, x21, x22 = C * p0 + E * q0 + F * r0, C * p1 + E * q1 + F * r1, C * p2 + E * q2 + F * r2
    # J* = J_m − J_b X (eq. 2's generalized Jacobian)
    (j0, j1, j2, j3, j4, j5), (k0, k1, k2, k3, k4, k5) = J
    J_star = ((j3 - (j0 * x00 + j1 * x10 + j2 * x20), j4 - (j0 * x01 + j1 * x11 + j2 * x21),
               j5 - (j0 * x02 + j1 * x12 + j2 * x22)),
              (k3 - (k0 * x00 + k1 * x10 + k2 * x20), k4 - (k0 * x01 + k1 * x11 + k2 * x21),
               k5 - (k0 * x02 + k1 * x12 + k2 * x22)))
    # H* = H_m − H_bmᵀ X (eq. 1's M), symmetric
    h00 = M3[3] - (p0 * x00 + q0 * x10 + r0 * x20)
    h01 = M3[4] - (p0 * x01 + q0 * x11 + r0 * x21)
    h02 = M3[5] - (p0 * x02 + q0 * x12 + r0 * x22)
    h11 = M4[4] - (p1 * x01 + q1 * x11 + r1 * x21)
    h12 = M4[5] - (p1 * x02 + q1 * x12 + r1 * x22)
    h22 = M5[5] - (p2 * x02 + q2 * x12 + r2 * x22)
    # c* = C_m − Xᵀ C_b (eq. 1's h)
    C0, C1, C2, C3, C4, C5 = bias
    c_star = (C3 - (x00 * C0 + x10 * C1 + x20 * C2), C4 - (x01 * C0 + x11 * C1 + x21 * C2),
              C5 - (x02 * C0 + x12 * C1 + x22 * C2))
    return (((A, B, C), (B, D, E), (C, E, F)), ((x00, x01, x02), (x10, x11, x12), (x20, x21, x22)), J_star,
            ((h00, h01, h02), (h01, h11, h12), (h02, h12, h22)), c_star)


def pseudo_inverse(J_star: tuple) -> tuple:
    """J*⁺ [3×2] = J*ᵀ(J*J*ᵀ + μ²I)⁻¹ and (J*J*ᵀ + μ²I)⁻¹ [2×2] as row tuples, from J* [2×3] rows.

    μ = 0 (the exact Moore–Penrose inverse) unless σ_min(J*) < ``SINGULAR_SIGMA``; below
    it, damped least squares keeps J*⁺ bounded and continuous at the stretched arm.
    """
    (j00, j01, j02), (j10, j11, j12) = J_star
    # J*J*ᵀ = [[a, b], [b, c]] and its closed-form inverse
    a = j00 * j00 + j01 * j01 + j02 * j02
    b = j00 * j10 + j01 * j11 + j02 * j12
    c = j10 * j10 + j11 * j11 + j12 * j12
    det = a * c - b * b
    top = 0.5 * (a + c) + math.hypot(0.5 * (a - c), b)  # largest eigenvalue
    sigma2 = det / top if top > 0.0 else 0.0  # smallest eigenvalue σ_min², without cancellation
    if sigma2 < SINGULAR_SIGMA**2:  # damped least squares near the singularity
        mu2 = (1.0 - max(sigma2, 0.0) / SINGULAR_SIGMA**2) * SINGULAR_DAMPING**2
        a, c = a + mu2, c + mu2
        det = a * c - b * b
    ia, ib, ic = c / det, -b / det, a / det
    return (((j00 * ia + j10 * ib, j00 * ib + j10 * ic),
             (j01 * ia + j11 * ib, j01 * ib + j11 * ic),
             (j02 * ia + j12 * ib, j02 * ib + j12 * ic)), ((ia, ib), (ib, ic)))


def _frozen(rows) -> np.ndarray:
    array = np.array(rows)
    array.flags.writeable = False
    return array


@dataclass
class MujocoTerms:
    """Reduced free-floating quantities at one state (see module docstring); read-only arrays.

    Attributes:
        M: [6×6] full mass matrix.
        Hb_inv: [3×3] H_b⁻¹.
        X: [3×3] H_b⁻¹ H_bm.
        Y: [6×3] [−X; I]: generalized velocities per joint rate under zero momentum.
        J_hand: [2×6] hand Jacobian over all dofs, inertial frame.
        J_star: [2×3] generalized Jacobian J*, inertial frame.
        H_star: [3×3] generalized inertia H* [kg·m²].
        c_star: [3] reduced bias c* [N·m].
        F: [3] attitude row, q̇0 = F·q̇ (eq. 16).
    """

    M: np.ndarray
    Hb_inv: np.ndarray
    X: np.ndarray
    Y: np.ndarray
    J_hand: np.ndarray
    J_star: np.ndarray
    H_star: np.ndarray
    c_star: np.ndarray
    F: np.ndarray
    _pinv: tuple[np.ndarray, np.ndarray] | None = field(default=None, init=False, repr=False, compare=False)
    _null: np.ndarray | None = field(default=None, init=False, repr=False, compare=False)

    def pinv_and_null(self) -> tuple[np.ndarray, np.ndarray]:
        """J*⁺ [3×2] and the null-space projector I − J*⁺J* [3×3] (see :func:`pseudo_inverse`).

        Computed once per state (read-only arrays, shared by every caller).
        """
        J_pinv, _ = self.pinv()
        if self._null is None:
            self._null = _EYE3 - J_pinv @ self.J_star
            self._null.flags.writeable = False
        return J_pinv, self._null

    def pinv(self) -> tuple[np.ndarray, np.ndarray]:
        """(J*⁺ [3×2], (J*J*ᵀ + μ²I)⁻¹ [2×2]) of :func:`pseudo_inverse`, cached."""
        if self._pinv is None:
            J_pinv, gram_inv = pseudo_inverse(self.J_star.tolist())
            self._pinv = (_frozen(J_pinv), _frozen(gram_inv))
        return self._pinv


_EYE3 = np.eye(N_ARM)


class MujocoReduction:
    """J*, H*, c*, F and their derivatives from MuJoCo's own mass matrix, Jacobian and bias forces.

    The independent reference the kernel's closed forms (``envs.kernel.terms``) are tested against.

    The caller must have run ``mj_forward`` (or the position and velocity stages) on
    ``data`` first; nothing here advances or re-evaluates the simulation.
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        validate_model(model)
        self.model = model
        self.params = robot_parameters(model)
        self.hand_site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, HAND_SITE)
        self.body_ids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in ROBOT_BODIES])
        self._body_list = tuple(int(b) for b in self.body_ids)
        # Scratch for reduced(): MuJoCo writes M and the hand Jacobian here, then they are read as lists.
        self._M = np.empty((6, 6))
        self._jac = np.empty((3, 6))
        # Constant structure of the arm-joint derivatives (reduced_derivatives): for planar hinges,
        # ∂²p/∂q_j∂q_k = −(p − o_m) with m = max(j, k) = ẑ × (ẑ × (p − o_m)), hinge column m of
        # ∂p/∂q̃ turned by +90° (zero where hinge m does not move p, like the column itself). So
        # Σ_j ∂²p/∂q_j∂q_k Y_hj = Σ_m turned_m Q_mk with Q_mk = Σ_j [max(j, k) = m] Y_hj.
        hinges = np.arange(4)  # base_yaw, q1, q2, q3
        arm_max_jk = np.maximum.outer(hinges, hinges)[1:]  # [3(k)×4(j)], k over the arm hinges q1..q3
        self._max_selector = (arm_max_jk[None] == hinges[:, None, None]).astype(float)  # [4(m)×3(k)×4(j)]
        self._mass_weights = self.params.masses[:, None, None]  # [4×1×1] kg
        self._turn = np.array([-1.0, 1.0])[:, None]  # (x, y) → (−y, x) after swapping the rows

    def reduced(self, data: mujoco.MjData) -> tuple:
        """:func:`reduce_free_floating` at the current state: (H_b⁻¹, X, J*, H*, c*) as row tuples."""
        M, jac = self._M, self._jac
        mujoco.mj_fullM(self.model, data, M)
        mujoco.mj_jacSite(self.model, data, jac, None, self.hand_site)
        jx, jy, _ = jac.tolist()
        return reduce_free_floating(M.tolist(), (jx, jy), data.qfrc_bias.tolist())

    def compute(self, data: mujoco.MjData) -> MujocoTerms:
        """Reduced quantities at the current (already forwarded) state, as read-only arrays."""
        Hb_inv, X, J_star, H_star, c_star = self.reduced(data)
        (x00, x01, x02), (x10, x11, x12), (x20, x21, x22) = X
        # One array, read-only, and views into it: rows 0–5 Y = [−X; I], 6–8 X, 9–11 H_b⁻¹,
        # 12–13 J*, 14–16 H*, 17 c*.
        rows = _frozen(((-x00, -x01, -x02), (-x10, -x11, -x12), (-x20, -x21, -x22), (1.0, 0.0, 0.0),
                        (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), *X, *Hb_inv, *J_star, *H_star, c_star))
        return MujocoTerms(M=_frozen(self._M), Hb_inv=rows[9:12], X=rows[6:9], Y=rows[:6],
                                 J_hand=_frozen(self._jac[:2]), J_star=rows[12:14], H_star=rows[14:17],
                                 c_star=rows[17], F=rows[2])  # F = −X[attitude row], eqs. 16–17

    # ------------------------------------------------------------------ derivatives
    def reduced_derivatives(self, terms: MujocoTerms, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """∂H*/∂q_k [3×3×3] and ∂J*/∂q_k [3×2×3] for the arm joints k = 1..3.

        Partial derivatives at fixed base pose; the base attitude enters G only by a
        rigid rotation and is handled in ``envs.dme``.

        With Y = [−X; I] [6×3] (so J* = J_hand Y and H* = Yᵀ M Y), the terms in ∂Y cancel
        in ∂H* because M Y = [0; H*]:

            ∂H*_k = Yᵀ ∂M_k Y = Z_k + Z_kᵀ,  Z_k = Σ_b m_b (∂J_b,k Y)ᵀ (J_b Y)
            ∂X_k  = H_b⁻¹ (∂M_k Y)[base rows],   ∂J*_k = ∂J_hand,k Y − J_hand,b ∂X_k

        with J_b the CoM Jacobian of body b [2×6]; the rotational inertia is constant in q.
        Equal to the chain rule on the full ∂M and ∂J_hand (tested against it).
        """
        model = self.model
        # Positional Jacobians [5×3×6] of the body CoMs and the hand (MuJoCo, one call each).
        jac = np.empty((5, 3, 6))
        jac_body_com = mujoco.mj_jacBodyCom
        b0, b1, b2, b3 = self._body_list
        jac_body_com(model, data, jac[0], None, b0)
        jac_body_com(model, data, jac[1], None, b1)
        jac_body_com(model, data, jac[2], None, b2)
        jac_body_com(model, data, jac[3], None, b3)
        mujoco.mj_jacSite(model, data, jac[4], None, self.hand_site)
        J = jac[:, :2]  # [5×2×6], planar rows
        Y = terms.Y
        # ndarray.dot, not @, throughout: the same contractions with a third of the call overhead
        # on these tiny arrays; layouts are chosen so that reshapes are free.
        A = J.dot(Y)  # [5×2×3] J_p Y (zero-momentum point Jacobians); A[4] = J*
        turned = J[:, ::-1, 2:] * self._turn  # [5×2×4(m)] hinge columns turned by +90°
        Q = self._max_selector.dot(Y[2:]).reshape(4, 9)  # [m, (k, l)]
        dA = turned.dot(Q)  # [5×2×(k, l)] ∂J_p/∂q_k Y (∂J has no slide columns)
        dA_bodies = dA[:4].reshape(8, 9)  # [(b, xy), (k, l)]
        mA = (A[:4] * self._mass_weights).reshape(8, 3)  # [(b, xy), j] m_b J_b Y
        Z = dA_bodies.T.dot(mA).reshape(3, 3, 3)  # [k, l, j] Σ_b m_b (∂J_b,k Y)ᵀ J_b Y
        dH_star = Z + Z.transpose(0, 2, 1)
        # (∂M_k Y)[:3] = Σ_b m_b J_b[:, :3]ᵀ ∂J_b,k Y + Σ_b m_b ∂J_b,k[:, :3]ᵀ J_b Y, [row, (k, l)]; of
        # ∂J_b,k[:, :3] only the base-yaw column is non-zero: hinge column max(0, k) = k turned.
        dMY = (J[:4, :, :3] * self._mass_weights).reshape(8, 3).T.dot(dA_bodies)
        dMY[2] += turned[:4].reshape(8, 4)[:, 1:].T.dot(mA).reshape(9)
        dX = terms.Hb_inv.dot(dMY)  # ∂X_k = H_b⁻¹ (∂M_k Y)[:3]
        # ∂J*_k = ∂J_hand,k Y − J_hand,b ∂X_k
        dJ_star = (dA[4] - J[4, :, :3].dot(dX)).reshape(2, 3, 3).transpose(1, 0, 2)
        return dH_star, dJ_star



_HINGE_JOINTS = np.arange(2, 6)  # base_yaw, q1, q2, q3
_MAX_JK = np.maximum.outer(np.arange(4), np.arange(4))


def jacobian_derivatives(dynamics: "MujocoReduction", data: mujoco.MjData
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Analytic planar Jacobians, mass matrix and their derivatives.

    Uses the planar identities for hinge axes along z: ∂p/∂q_j = ẑ × (p − o_j) and
    ∂²p/∂q_j∂q_k = −(p − o_max(j,k)), with o_j the anchor of hinge j.

    Returns:
        M: [6×6] mass matrix (equals ``mj_fullM``; tested).
        dM: [4×6×6] ∂M/∂q̃_k for k over the hinges (base_yaw, q1, q2, q3).
        J_hand: [2×6] hand Jacobian.
        dJ_hand: [4×2×6] ∂J_hand/∂q̃_k, same k.
    """
    coms = data.xipos[dynamics.body_ids, :2]
    anchors = data.xanchor[_HINGE_JOINTS, :2]
    hand = data.site_xpos[dynamics.hand_site, :2]
    points = np.vstack([coms, hand[None]])  # [5×2]
    owner = np.array([0, 1, 2, 3, 3])  # robot body moving each point
    moved = np.arange(4)[None, :] <= owner[:, None]  # [5×4] hinge j moves point p
    rel = points[:, None, :] - anchors[None, :, :]  # [5×4×2] p − o_j
    J = np.zeros((5, 2, 6))
    J[:, 0, 0] = 1.0
    J[:, 1, 1] = 1.0
    J[:, 0, 2:] = -rel[:, :, 1] * moved
    J[:, 1, 2:] = rel[:, :, 0] * moved
    both = moved[:, :, None] & moved[:, None, :]  # [5×4×4]
    hess = -rel[:, _MAX_JK, :] * both[..., None]  # [5×4(j)×4(k)×2]
    dJ = np.zeros((5, 4, 2, 6))
    dJ[:, :, :, 2:] = hess.transpose(0, 2, 3, 1)  # [p, k, xy, j]
    masses = dynamics.params.masses
    inertias = dynamics.params.inertias_zz
    Jc, dJc = J[:4], dJ[:4]
    J_omega = np.zeros((4, 6))
    J_omega[:, 2:] = moved[:4]
    M = np.einsum("b,bij,bik->jk", masses, Jc, Jc) + np.einsum("b,bj,bk->jk", inertias, J_omega, J_omega)
    half = np.einsum("b,bkij,bil->kjl", masses, dJc, Jc)
    dM = half + half.transpose(0, 2, 1)
    return M, dM, J[4], dJ[4]


def closed_form_axis_rate(G: np.ndarray, dG: np.ndarray) -> np.ndarray:
    """dα for perturbations dG [K×2×2] of G, from α = ½·atan2(2b, a − c) + π/2.

    dα = [(a − c)·db − b·(da − dc)] / ((a − c)² + 4b²); the denominator is (λ₁ − λ₂)².
    Undamped: checks :func:`envs.dme.eigenvector_sensitivity`.
    """
    a, b, c = G[0, 0], G[0, 1], G[1, 1]
    da, db, dc = dG[:, 0, 0], dG[:, 0, 1], dG[:, 1, 1]
    return ((a - c) * db - b * (da - dc)) / ((a - c) ** 2 + 4 * b**2)


def damped_pinv(A: np.ndarray, damping: float) -> np.ndarray:
    """The damped least-squares inverse Aᵀ(AAᵀ + μ²I)⁻¹ = V σ/(σ² + μ²) Uᵀ [n×m] of A [m×n], by the SVD.

    The general form the DME law's rank-one closed form (``envs.kernel.dme_null_velocity``) is checked against.
    """
    U, sigma, Vt = np.linalg.svd(A, full_matrices=False)
    return (Vt.T * (sigma / (sigma**2 + float(damping) ** 2))) @ U.T
