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
from scipy.linalg import lapack

#: Damped least squares for J*⁺ (see :meth:`FreeFloatingTerms.pinv_and_null`). Below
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
N_BASE = 3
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


@dataclass
class FreeFloatingTerms:
    """Reduced free-floating quantities at one state (see module docstring).

    Attributes:
        M: [6×6] full mass matrix.
        X: [3×3] H_b⁻¹ H_bm.
        J_hand: [2×6] hand Jacobian over all dofs, inertial frame.
        J_star: [2×3] generalized Jacobian J*, inertial frame.
        H_star: [3×3] generalized inertia H* [kg·m²].
        c_star: [3] reduced bias c* [N·m].
        F: [3] attitude row, q̇0 = F·q̇.
    """

    M: np.ndarray
    X: np.ndarray
    J_hand: np.ndarray
    J_star: np.ndarray
    H_star: np.ndarray
    c_star: np.ndarray
    F: np.ndarray
    # Cholesky factor of H_b from LAPACK dposv (upper triangle), reused for ∂X.
    hb_factor: np.ndarray | None = field(default=None, repr=False, compare=False)
    # [6×3] Y = [−X; I]: generalized velocities per joint rate under zero momentum.
    Y: np.ndarray | None = field(default=None, repr=False, compare=False)
    _pinv: tuple[np.ndarray, np.ndarray] | None = field(default=None, init=False, repr=False, compare=False)
    _null: np.ndarray | None = field(default=None, init=False, repr=False, compare=False)

    def pinv_and_null(self) -> tuple[np.ndarray, np.ndarray]:
        """J*⁺ [3×2] = J*ᵀ(J*J*ᵀ)⁻¹ and the null-space projector I − J*⁺J* [3×3].

        Computed once per state (read-only arrays, shared by every caller). Near the
        stretched-arm singularity (σ_min(J*) < ``SINGULAR_SIGMA``) J*⁺ is the damped
        least-squares inverse J*ᵀ(J*J*ᵀ + μ²I)⁻¹, which stays bounded; elsewhere it is the
        exact pseudo-inverse.
        """
        J_pinv, _ = self.pinv()
        if self._null is None:
            self._null = _EYE3 - J_pinv @ self.J_star
            self._null.flags.writeable = False
        return J_pinv, self._null

    def pinv(self) -> tuple[np.ndarray, np.ndarray]:
        """(J*⁺ [3×2], (J*J*ᵀ + μ²I)⁻¹ [2×2]); μ = 0 unless σ_min(J*) < ``SINGULAR_SIGMA``."""
        if self._pinv is None:
            (j00, j01, j02), (j10, j11, j12) = self.J_star.tolist()
            # J*J*ᵀ = [[a, b], [b, c]] and its closed-form inverse (scalar arithmetic: no
            # numpy.linalg overhead on a 2×2).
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
            J_pinv = np.array([[j00 * ia + j10 * ib, j00 * ib + j10 * ic],
                               [j01 * ia + j11 * ib, j01 * ib + j11 * ic],
                               [j02 * ia + j12 * ib, j02 * ib + j12 * ic]])  # J*ᵀ (J*J*ᵀ + μ²I)⁻¹
            gram_inv = np.array([[ia, ib], [ib, ic]])
            J_pinv.flags.writeable = False
            gram_inv.flags.writeable = False
            self._pinv = (J_pinv, gram_inv)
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
        self.hinge_ids = np.arange(2, 6)  # base_yaw, q1, q2, q3
        # Planar Hessian helper: ∂²p/∂q_j∂q_k = −(p − o_max(j,k)) for revolute j, k.
        self._max_jk = np.maximum.outer(np.arange(4), np.arange(4))
        # Constant structure of the arm-joint derivatives (reduced_derivatives): with m = max(j, k),
        # ∂²p/∂q_j∂q_k = −(p − o_m) = ẑ × (ẑ × (p − o_m)) is hinge column m of ∂p/∂q̃ turned by
        # +90° (zero where hinge m does not move p, like the column itself). So
        # Σ_j ∂²p/∂q_j∂q_k Y_hj = Σ_m turned_m Q_mk with Q_mk = Σ_j [max(j, k) = m] Y_hj.
        arm_max_jk = self._max_jk[1:]  # [3(k)×4(j)], k over the arm hinges q1..q3
        self._max_selector = (arm_max_jk[None] == np.arange(4)[:, None, None]).astype(float)  # [4(m)×3(k)×4(j)]
        self._mass_weights = self.params.masses[:, None, None]  # [4×1×1] kg
        self._turn = np.array([-1.0, 1.0])[:, None]  # (x, y) → (−y, x) after swapping the rows

    def compute(self, data: mujoco.MjData) -> FreeFloatingTerms:
        """Reduced quantities at the current (already forwarded) state."""
        # One buffer: rows 0–5 the mass matrix, rows 6–8 the hand's positional Jacobian, so
        # rows 3–7 are [H_bmᵀ H_m; J_hand] and one product with Y = [−X; I] gives H* and J*.
        buf = np.empty((9, 6))
        M = buf[:6]
        mujoco.mj_fullM(self.model, data, M)
        mujoco.mj_jacSite(self.model, data, buf[6:], None, self.hand_site)
        # H_b is symmetric positive definite: one Cholesky solve (LAPACK, no numpy.linalg overhead).
        factor, X, info = lapack.dposv(M[:3, :3], M[:3, 3:])
        if info != 0:
            factor, X = None, np.linalg.solve(M[:3, :3], M[:3, 3:])  # raises LinAlgError if singular
        Y = np.concatenate((-X, _EYE3))  # [6×3] all velocities per joint rate, zero momentum
        Y.flags.writeable = False  # F below is a view of it, and reduced_derivatives reads it
        HJ = buf[3:8].dot(Y)  # [H_m − H_bmᵀX; J_m − J_b X] (ndarray.dot: less call overhead than @)
        return FreeFloatingTerms(
            M=M,
            X=X,
            J_hand=buf[6:8],
            J_star=HJ[3:],
            H_star=HJ[:3],
            c_star=data.qfrc_bias.dot(Y),  # C_m − Xᵀ C_b
            F=Y[2],  # −X[attitude row], eq. 16–17
            hb_factor=factor,
            Y=Y,
        )

    # ------------------------------------------------------------------ derivatives
    def planar_kinematics(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Body CoMs [4×2], hinge anchors [4×2] and hand [2], inertial frame [m]."""
        return (data.xipos[self.body_ids, :2], data.xanchor[self.hinge_ids, :2], data.site_xpos[self.hand_site, :2])

    def jacobian_derivatives(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Analytic planar Jacobians, mass matrix and their derivatives.

        Uses the planar identities for hinge axes along z: ∂p/∂q_j = ẑ × (p − o_j) and
        ∂²p/∂q_j∂q_k = −(p − o_max(j,k)), with o_j the anchor of hinge j.

        Returns:
            M: [6×6] mass matrix (equals ``mj_fullM``; tested).
            dM: [4×6×6] ∂M/∂q̃_k for k over the hinges (base_yaw, q1, q2, q3).
            J_hand: [2×6] hand Jacobian.
            dJ_hand: [4×2×6] ∂J_hand/∂q̃_k, same k.
        """
        coms, anchors, hand = self.planar_kinematics(data)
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
        hess = -rel[:, self._max_jk, :] * both[..., None]  # [5×4(j)×4(k)×2]
        dJ = np.zeros((5, 4, 2, 6))
        dJ[:, :, :, 2:] = hess.transpose(0, 2, 3, 1)  # [p, k, xy, j]
        masses = self.params.masses
        inertias = self.params.inertias_zz
        Jc, dJc = J[:4], dJ[:4]
        J_omega = np.zeros((4, 6))
        J_omega[:, 2:] = moved[:4]
        M = np.einsum("b,bij,bik->jk", masses, Jc, Jc) + np.einsum("b,bj,bk->jk", inertias, J_omega, J_omega)
        half = np.einsum("b,bkij,bil->kjl", masses, dJc, Jc)
        dM = half + half.transpose(0, 2, 1)
        return M, dM, J[4], dJ[4]

    def reduced_derivatives(self, terms: FreeFloatingTerms, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """∂H*/∂q_k [3×3×3] and ∂J*/∂q_k [3×2×3] for the arm joints k = 1..3.

        Partial derivatives at fixed base pose; the base attitude enters G only by a
        rigid rotation and is handled in ``envs.dme``.

        With Y = [−X; I] [6×3] (so J* = J_hand Y and H* = Yᵀ M Y), the terms in ∂Y cancel
        in ∂H* because M Y = [0; H*]:

            ∂H*_k = Yᵀ ∂M_k Y = Z_k + Z_kᵀ,  Z_k = Σ_b m_b (∂J_b,k Y)ᵀ (J_b Y)
            ∂X_k  = H_b⁻¹ (∂M_k Y)[base rows],   ∂J*_k = ∂J_hand,k Y − J_hand,b ∂X_k

        with J_b the CoM Jacobian of body b [2×6]; the rotational inertia is constant in q.
        Equal to differentiating :meth:`jacobian_derivatives`' M and J (tested).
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
        Y = terms.Y if terms.Y is not None else np.concatenate((-terms.X, _EYE3))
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
        if terms.hb_factor is not None:
            dX, _ = lapack.dpotrs(terms.hb_factor, dMY)  # ∂X_k = H_b⁻¹ (∂M_k Y)[:3]
        else:
            dX = np.linalg.solve(terms.M[:3, :3], dMY)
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


def zero_momentum_base_velocity(terms: FreeFloatingTerms, qdot: np.ndarray) -> np.ndarray:
    """Base velocity [3] (ẋ_b, ẏ_b, q̇0) that keeps momentum zero for joint rates ``qdot`` [3]."""
    return -terms.X @ qdot
