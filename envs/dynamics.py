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

from dataclasses import dataclass

import mujoco
import numpy as np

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

    def pinv_and_null(self) -> tuple[np.ndarray, np.ndarray]:
        """J*⁺ [3×2] = J*ᵀ(J*J*ᵀ)⁻¹ and the null-space projector I − J*⁺J* [3×3]."""
        J = self.J_star
        J_pinv = np.linalg.solve(J @ J.T, J).T
        return J_pinv, np.eye(N_ARM) - J_pinv @ J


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
        self.hinge_ids = np.arange(2, 6)  # base_yaw, q1, q2, q3
        self._M = np.zeros((6, 6))
        self._jacp = np.zeros((3, 6))
        # Planar Hessian helper: ∂²p/∂q_j∂q_k = −(p − o_max(j,k)) for revolute j, k.
        self._max_jk = np.maximum.outer(np.arange(4), np.arange(4))

    def compute(self, data: mujoco.MjData) -> FreeFloatingTerms:
        """Reduced quantities at the current (already forwarded) state."""
        mujoco.mj_fullM(self.model, data, self._M)
        mujoco.mj_jacSite(self.model, data, self._jacp, None, self.hand_site)
        M = self._M.copy()
        J_hand = self._jacp[:2].copy()
        bias = data.qfrc_bias
        H_b, H_bm, H_m = M[:3, :3], M[:3, 3:], M[3:, 3:]
        X = np.linalg.solve(H_b, H_bm)
        return FreeFloatingTerms(
            M=M,
            X=X,
            J_hand=J_hand,
            J_star=J_hand[:, 3:] - J_hand[:, :3] @ X,
            H_star=H_m - H_bm.T @ X,
            c_star=bias[3:] - X.T @ bias[:3],
            F=-X[2].copy(),  # eq. 16–17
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
        """
        _, dM_all, _, dJ_all = self.jacobian_derivatives(data)
        dM, dJh = dM_all[1:], dJ_all[1:]
        X, J_b = terms.X, terms.J_hand[:, :3]
        dH_b, dH_bm, dH_m = dM[:, :3, :3], dM[:, :3, 3:], dM[:, 3:, 3:]
        H_b = terms.M[:3, :3]
        # d(X) = H_b⁻¹ (dH_bm − dH_b X)
        dX = np.linalg.solve(H_b[None], dH_bm - dH_b @ X)
        dH_star = dH_m - dH_bm.transpose(0, 2, 1) @ X - X.T @ dH_bm + X.T @ dH_b @ X
        dJ_star = dJh[:, :, 3:] - dJh[:, :, :3] @ X - J_b @ dX
        return dH_star, dJ_star


def momentum(model: mujoco.MjModel, data: mujoco.MjData) -> tuple[np.ndarray, float, float]:
    """System momentum in the inertial frame, from a forwarded ``data``.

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
    params = robot_parameters(model)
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
