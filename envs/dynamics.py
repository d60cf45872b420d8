"""What reads MuJoCo: the robot's parameters from the compiled MJCF, its checks, the momentum, and the
episode's plant (:class:`Plant`: a payload at the hand and mass ratios written into the model).

Generalized coordinates follow the MJCF: ``q̃ = (x_b, y_b, q0, q1, q2, q3)`` where ``(x_b, y_b)`` is
the base's centre of mass [m] and ``q0`` its attitude [rad], both in the inertial frame, and
``q = (q1, q2, q3)`` are the arm's joint angles [rad].

With no external force and the system starting at rest, linear and angular momentum stay zero,
so the base is driven by the arm alone. The reduced, arm-only quantities (paper eqs. 1–2, 16)

    J*  [2×3]  generalized Jacobian, inertial frame   (v = J* q̇, eq. 2)
    H*  [3×3]  generalized inertia                      (H* q̈ + c* = τ, eq. 1 with M ≡ H*)
    c*  [3]    reduced bias (Coriolis/centrifugal)      (eq. 1's h)
    F   [3]    attitude row                             (q̇0 = F q̇, eq. 16)

are the kernel's closed forms (``envs.kernel.terms``) with the constants :func:`chain_constants`
reads here; the tests check them against ``tests/reference_dynamics.py``, an independent NumPy model
of the 6-dof system, itself checked against MuJoCo's own mass matrix, Jacobians, bias forces and
momentum.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

BASE_JOINTS = ("base_x", "base_y", "base_yaw")
ARM_JOINTS = ("q1", "q2", "q3")
ROBOT_BODIES = ("base", "link1", "link2", "link3")
HAND_SITE = "hand"
#: The body that carries a captured object: a point mass welded at the hand (optional in an MJCF; the env
#: sets its mass, ``payload_mass``, whatever the MJCF gives it).
PAYLOAD_BODY = "payload"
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
        low, high = model.actuator_forcerange[i]
        _require(not model.actuator_ctrllimited[i] and (not model.actuator_forcelimited[i] or low == -high < 0),
                 f"actuator {i} must not clip the controller (a torque limit is symmetric: the env's torque_limit)")
    hand = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, HAND_SITE)
    _require(hand >= 0, "site 'hand' missing")
    for name in ROBOT_BODIES:
        _require(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name) >= 0, f"body {name!r} missing")
    payload = payload_body(model)
    if payload >= 0:
        link3 = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ROBOT_BODIES[-1])
        _require(model.body_parentid[payload] == link3 and model.body_jntnum[payload] == 0,
                 f"body {PAYLOAD_BODY!r} must be welded to {ROBOT_BODIES[-1]!r} (a child without joints)")
        _require(model.site_bodyid[hand] == link3 and np.allclose(model.body_pos[payload], model.site_pos[hand]),
                 f"body {PAYLOAD_BODY!r} must sit at the hand site")
        _require(np.allclose(model.body_ipos[payload], 0.0) and np.allclose(model.body_inertia[payload], 0.0),
                 f"body {PAYLOAD_BODY!r} must be a point mass (centre of mass at its origin, no inertia)")


def payload_body(model: mujoco.MjModel) -> int:
    """The id of the ``payload`` body (a point mass at the hand), or −1 if the MJCF has none."""
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, PAYLOAD_BODY)


def payload_mass(model: mujoco.MjModel) -> float:
    """The mass [kg] the model's ``payload`` body carries now (0 without one)."""
    body = payload_body(model)
    return float(model.body_mass[body]) if body >= 0 else 0.0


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

def chain_constants(model: mujoco.MjModel, payload_mass: float = 0.0) -> np.ndarray:
    """The kernel's constants of the compiled model (``envs.kernel.chain_model``), a point mass
    ``payload_mass`` [kg] at the hand included.

    Raises:
        ValueError: if the model is not a planar chain of rods along their bodies' x axes (joints,
            centres of mass and the hand on them, the base's centre of mass at its frame origin).
    """
    from envs.kernel import chain_model

    validate_model(model)
    bodies = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in ROBOT_BODIES]
    hand = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, HAND_SITE)
    off_axis = [model.body_pos[b][1] for b in bodies[1:]] + [model.body_ipos[b][1] for b in bodies]
    off_axis += [model.site_pos[hand][1], *model.body_ipos[bodies[0]][:1]]
    if not np.allclose(off_axis, 0.0, atol=1e-12):
        raise ValueError("the kernel supports links whose joints, centres of mass and hand lie on the body x "
                         "axes, with the base's centre of mass at its frame origin")
    p = robot_parameters(model)
    return chain_model(p.masses, p.inertias_zz, p.link_lengths, p.com_offsets, p.mount_offset, payload_mass)


@dataclass(frozen=True)
class PlantError:
    """One episode's plant against the MJCF's robot (what MuJoCo carries and integrates).

    Attributes:
        payload_mass: kg, the point mass at the hand (the ``payload`` body).
        mass_ratios: [4] the robot bodies' masses over the MJCF's (base, links 1–3).
        inertia_ratios: [4] their inertias over the MJCF's (every principal axis).
    """

    payload_mass: float = 0.0
    mass_ratios: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)
    inertia_ratios: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)

    @property
    def is_nominal(self) -> bool:
        """The MJCF's robot, unloaded."""
        return self == PlantError()

    def as_options(self) -> dict[str, Any]:
        """The ``reset`` options that give this plant again (``payload_mass``, ``mass_ratios``, ``inertia_ratios``)."""
        return {"payload_mass": self.payload_mass, "mass_ratios": list(self.mass_ratios),
                "inertia_ratios": list(self.inertia_ratios)}


class Plant:
    """The mass properties of a compiled model, set per episode; the MJCF's are kept aside.

    ``apply`` writes a :class:`PlantError` into the model (``body_mass``, ``body_inertia`` of the
    robot's bodies and the payload's mass) and recomputes MuJoCo's derived constants
    (``mj_setConst``: the subtree masses its centre of mass uses); it touches the model only when the
    plant changes, so an unloaded, unperturbed episode runs on the model exactly as compiled.

    Args:
        model: the compiled MJCF (its masses and inertias are the nominal robot's).
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        validate_model(model)
        self.model = model
        self.bodies = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in ROBOT_BODIES])
        self.payload = payload_body(model)
        self._masses = model.body_mass[self.bodies].copy()
        self._inertias = model.body_inertia[self.bodies].copy()
        self.error = PlantError(payload_mass=payload_mass(model))
        self.params = robot_parameters(model)

    def apply(self, error: PlantError, data: mujoco.MjData) -> None:
        """Make the model this plant (``data`` is MuJoCo's scratch for ``mj_setConst``; reset it after).

        Raises:
            ValueError: for a payload on an MJCF without a ``payload`` body.
        """
        if error == self.error:
            return
        if error.payload_mass > 0.0 and self.payload < 0:
            raise ValueError(f"this MJCF has no {PAYLOAD_BODY!r} body (a point mass welded at the hand) to carry "
                             f"a payload of {error.payload_mass} kg")
        self.model.body_mass[self.bodies] = self._masses * np.asarray(error.mass_ratios)
        self.model.body_inertia[self.bodies] = self._inertias * np.asarray(error.inertia_ratios)[:, None]
        if self.payload >= 0:
            self.model.body_mass[self.payload] = error.payload_mass
        mujoco.mj_setConst(self.model, data)
        self.error = error
        self.params = robot_parameters(self.model)

    def chain(self) -> np.ndarray:
        """The kernel's constants of the plant as it is now (``chain_constants``, its payload included)."""
        return chain_constants(self.model, self.error.payload_mass)


@dataclass(frozen=True)
class FreeFloatingTerms:
    """The reduced free-floating quantities at one state (module docstring), inertial frame.

    Attributes:
        J_star: [2×3] J* [m/rad]; H_star: [3×3] H* [kg·m²]; c_star: [3] c* [N·m]; F: [3] q̇0 = F·q̇.
    """

    J_star: np.ndarray
    H_star: np.ndarray
    c_star: np.ndarray
    F: np.ndarray

    def pinv(self) -> tuple[np.ndarray, np.ndarray]:
        """(J*⁺ [3×2], (J*J*ᵀ + μ²I)⁻¹ [2×2]), damped as the controller's (``envs.rules.damped_gram_inverse``)."""
        from envs import kernel

        P, (ia, ib, ic, _) = kernel.pinv(*self.J_star.reshape(-1).tolist())
        return np.array(P).reshape(3, 2), np.array([[ia, ib], [ib, ic]])

    def pinv_and_null(self) -> tuple[np.ndarray, np.ndarray]:
        """J*⁺ [3×2] and the null-space projector I − J*⁺J* [3×3]."""
        P, _ = self.pinv()
        return P, np.eye(N_ARM) - P @ self.J_star


def momentum(model: mujoco.MjModel, data: mujoco.MjData,
             params: RobotParameters | None = None) -> tuple[np.ndarray, float, float]:
    """System momentum in the inertial frame, from a forwarded ``data``.

    ``params`` (default: read from ``model``) saves re-reading the robot on every call.

    Returns:
        P: [2] linear momentum [kg·m/s].
        L: angular momentum about the inertial origin, z [kg·m²/s].
        scale: Σ_b (m_b‖v_b‖ + I_b|ω_b|), the gross momentum of the moving bodies (the payload's
            m_p‖v_hand‖ included); the denominator of a relative drift.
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
    payload = payload_body(model)
    if payload >= 0 and model.body_mass[payload] > 0.0:  # a point mass: no inertia of its own
        mujoco.mj_jacBodyCom(model, data, jacp, None, payload)
        scale += model.body_mass[payload] * np.linalg.norm(jacp[:2] @ data.qvel)
    return P, L, float(scale)

