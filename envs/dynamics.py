"""Free-floating dynamics of the planar space manipulator, computed from MuJoCo.

Generalized coordinates follow the MJCF: ``q̃ = (x_b, y_b, q0, q1, q2, q3)`` where
``(x_b, y_b)`` is the base's centre of mass [m] and ``q0`` its attitude [rad], both in
the inertial frame, and ``q = (q1, q2, q3)`` are the arm's joint angles [rad].

With no external force and the system starting at rest, linear and angular momentum
stay zero, so the base is driven by the arm alone. Splitting the full mass matrix
into base (b) and arm (m) blocks gives the reduced, arm-only quantities::

    X   = H_b⁻¹ H_bm                      [3×3]  base velocity per joint velocity (negated)
    J*  = J_m − J_b X                     [2×3]  generalized Jacobian, inertial frame
    H*  = H_m − H_bmᵀ X                   [3×3]  generalized inertia
    c*  = C_m − Xᵀ C_b                    [3]    reduced bias (Coriolis/centrifugal)
    F   = −X[attitude row]                [1×3]  base attitude rate, q̇0 = F q̇  (paper eq. 16)

so that ``H* q̈ + c* = τ`` (paper eq. 1 with M ≡ H*, h ≡ c*) and ``v = J* q̇`` (eq. 2).

Everything here reads the robot from the compiled ``MjModel``; no physical parameter
is repeated in code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

#: Damped least squares for J*⁺ (see :func:`pseudo_inverse`). Below
#: ``SINGULAR_SIGMA`` [m/rad] of the smallest singular value σ of J*, J*J*ᵀ gets
#: μ²I with μ² = (1 − σ²/SINGULAR_SIGMA²)·SINGULAR_DAMPING² [m²/rad²]: zero at the
#: threshold (so J*⁺ is continuous), SINGULAR_DAMPING² at the stretched arm. Tasks keep
#: σ above 0.5 m (the reach margin), so normal operation never sees the damping.
SINGULAR_SIGMA = 0.05
SINGULAR_DAMPING = 0.05

BASE_JOINTS = ("base_x", "base_y", "base_yaw")
ARM_JOINTS = ("q1", "q2", "q3")
ROBOT_BODIES = ("base", "link1", "link2", "link3")
HAND_SITE = "hand"
N_ARM = 3


@dataclass(frozen=True)
class RobotParameters:
    """Physical parameters read from the compiled model (SI units).

    Attributes:
        masses: [4] kg, base then links 1–3.
        inertias_zz: [4] kg·m², about each body's centre of mass, axis z.
        link_lengths: [3] m, joint-to-joint (link 3: joint 3 to the hand site).
        com_offsets: [3] m, joint to the link's centre of mass, along the link.
        mount_offset: m, base centre of mass to joint 1, along the base x axis.
    """

    masses: np.ndarray
    inertias_zz: np.ndarray
    link_lengths: np.ndarray
    com_offsets: np.ndarray
    mount_offset: float

    @property
    def arm_reach(self) -> float:
        """Length of the stretched arm, joint 1 to the hand [m]."""
        return float(self.link_lengths.sum())


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ValueError(f"Unsupported space-manipulator model: {message}")


def validate_model(model: mujoco.MjModel) -> None:
    """Check that ``model`` is a planar free-floating 3-link manipulator.

    Raises:
        ValueError: naming the first property that does not hold.
    """
    _require(model.nq == 6 and model.nv == 6, f"expected 6 degrees of freedom, got nq={model.nq}, nv={model.nv}")
    _require(model.nu == 3, f"expected 3 actuators, got {model.nu}")
    expected_types = [mujoco.mjtJoint.mjJNT_SLIDE] * 2 + [mujoco.mjtJoint.mjJNT_HINGE] * 4
    for i, (name, jtype) in enumerate(zip(BASE_JOINTS + ARM_JOINTS, expected_types)):
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        _require(jid == i, f"joint {name!r} must exist and be joint {i} (qpos/qvel order)")
        _require(model.jnt_type[jid] == jtype, f"joint {name!r} has the wrong type")
        _require(model.jnt_dofadr[jid] == i, f"joint {name!r} must own dof {i}")
    _require(np.allclose(model.jnt_axis[0], [1, 0, 0]) and np.allclose(model.jnt_axis[1], [0, 1, 0]),
             "base slides must be along x and y")
    _require(np.allclose(model.jnt_axis[2:6], [0, 0, 1]), "all hinges must turn about +z (planar robot)")
    _require(np.allclose(model.opt.gravity, 0.0), "gravity must be zero")
    _require(not np.any(model.dof_damping) and not np.any(model.dof_armature)
             and not np.any(model.dof_frictionloss) and not np.any(model.jnt_stiffness),
             "damping, armature, friction and springs break momentum conservation")
    _require(not np.any(model.jnt_limited), "joint limits break momentum conservation")
    for i, jname in enumerate(ARM_JOINTS):
        _require(model.actuator_trnid[i, 0] == 3 + i, f"actuator {i} must drive joint {jname!r}")
        _require(not model.actuator_ctrllimited[i] and not model.actuator_forcelimited[i],
                 f"actuator {i} must not clip the controller")
    _require(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, HAND_SITE) >= 0, "site 'hand' missing")
    for name in ROBOT_BODIES:
        _require(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name) >= 0, f"body {name!r} missing")


def robot_parameters(model: mujoco.MjModel) -> RobotParameters:
    """Read masses, inertias, lengths and mount offset from the compiled model."""
    body_ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in ROBOT_BODIES]
    masses = model.body_mass[body_ids].copy()
    inertias = np.empty(4)
    for i, b in enumerate(body_ids):
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, model.body_iquat[b])
        rot = rot.reshape(3, 3)
        inertias[i] = (rot @ np.diag(model.body_inertia[b]) @ rot.T)[2, 2]
    hand = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, HAND_SITE)
    # Joint-to-joint distance: the next body's position in this body's frame.
    lengths = np.array([np.linalg.norm(model.body_pos[body_ids[2]][:2]),
                        np.linalg.norm(model.body_pos[body_ids[3]][:2]),
                        np.linalg.norm(model.site_pos[hand][:2])])
    com_offsets = np.array([np.linalg.norm(model.body_ipos[b][:2]) for b in body_ids[1:]])
    return RobotParameters(masses=masses, inertias_zz=inertias, link_lengths=lengths,
                           com_offsets=com_offsets, mount_offset=float(model.body_pos[body_ids[1]][0]))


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
class FreeFloatingTerms:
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


class FreeFloatingDynamics:
    """Computes J*, H*, c*, F and related quantities from an ``MjData``.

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

    def compute(self, data: mujoco.MjData) -> FreeFloatingTerms:
        """Reduced quantities at the current (already forwarded) state, as read-only arrays."""
        Hb_inv, X, J_star, H_star, c_star = self.reduced(data)
        (x00, x01, x02), (x10, x11, x12), (x20, x21, x22) = X
        # One array, read-only, and views into it: rows 0–5 Y = [−X; I], 6–8 X, 9–11 H_b⁻¹,
        # 12–13 J*, 14–16 H*, 17 c*.
        rows = _frozen(((-x00, -x01, -x02), (-x10, -x11, -x12), (-x20, -x21, -x22), (1.0, 0.0, 0.0),
                        (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), *X, *Hb_inv, *J_star, *H_star, c_star))
        return FreeFloatingTerms(M=_frozen(self._M), Hb_inv=rows[9:12], X=rows[6:9], Y=rows[:6],
                                 J_hand=_frozen(self._jac[:2]), J_star=rows[12:14], H_star=rows[14:17],
                                 c_star=rows[17], F=rows[2])  # F = −X[attitude row], eqs. 16–17

    # ------------------------------------------------------------------ derivatives
    def reduced_derivatives(self, terms: FreeFloatingTerms, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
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


def momentum(model: mujoco.MjModel, data: mujoco.MjData,
             params: RobotParameters | None = None) -> tuple[np.ndarray, float, float]:
    """System momentum in the inertial frame, from a forwarded ``data``.

    ``params`` (default: read from ``model``) saves re-reading the robot on every call.

    Returns:
        P: [2] linear momentum [kg·m/s].
        L: angular momentum about the inertial origin, z [kg·m²/s].
        scale: Σ_b (m_b‖v_b‖ + I_b|ω_b|), the gross momentum of the moving bodies; the
            denominator of a relative drift.
    """
    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ROBOT_BODIES[0])
    mujoco.mj_subtreeVel(model, data)
    mass = model.body_subtreemass[root]
    P = mass * data.subtree_linvel[root, :2]
    com = data.subtree_com[root, :2]
    L = float(data.subtree_angmom[root, 2] + com[0] * P[1] - com[1] * P[0])
    params = robot_parameters(model) if params is None else params
    jacp = np.zeros((3, model.nv))
    scale = 0.0
    for i, name in enumerate(ROBOT_BODIES):
        mujoco.mj_jacBodyCom(model, data, jacp, None, mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name))
        omega = data.qvel[2:3 + i].sum()  # planar: body i turns with every hinge up to its own
        scale += params.masses[i] * np.linalg.norm(jacp[:2] @ data.qvel) + params.inertias_zz[i] * abs(omega)
    return P, L, float(scale)

