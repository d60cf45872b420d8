"""An independent model of the free-floating planar arm in plain NumPy: the tests' reference.

The system is a planar tree of rigid bodies on a free base: generalized coordinates
``q̃ = (x_b, y_b, q0, q1, q2, q3)`` (two slides and four hinges about z, MuJoCo's qpos order),
zero gravity, no damping. Every constant (masses, z inertias about the centres of mass, body and
joint positions, centre-of-mass offsets, the hand site) is read from the compiled MJCF
(``mujoco.MjModel`` fields: ``body_mass``, ``body_inertia``, ``body_iquat``, ``body_ipos``,
``body_pos``, ``body_quat``, ``jnt_pos``, ``jnt_axis``, ``site_pos``), at every call, so a payload or
a mass ratio written into the model is seen. Nothing here imports the project.

Kinematics. Every point of body b is a sum of rotated constant vectors and slide displacements,

    p(q̃) = Σ_s q̃_s d_s + Σ_t R(φ_t + m_t·q̃) r_t,

one term t per body offset, joint anchor and point offset along the path from the world to the
point, with m_t [6] the hinges that turn the term's frame. Hence, exactly,

    ∂p/∂q̃_j   = d_j + Σ_t m_tj S R(·) r_t            (S = rotation by +90°)
    ∂²p/∂q̃_j∂q̃_k = −Σ_t m_tj m_tk R(·) r_t,

and the body's angular velocity is ω = m_b·q̇̃ with m_b its frame's hinge row.

Dynamics (Lagrange). ``M = Σ_b m_b J_bᵀ J_b + I_b m_bᵀ m_b`` with J_b the Jacobian of b's centre
of mass; Coriolis/centrifugal forces by the Christoffel symbols of ∂M/∂q̃,
``c_i = Σ_jk ½(∂_k M_ij + ∂_j M_ik − ∂_i M_jk) q̇̃_j q̇̃_k``; accelerations ``np.linalg.solve(M, Bτ − c)``.

Zero momentum. The base rows of ``M q̇̃`` are the momentum conjugate to the base coordinates
(linear momentum and the angular momentum about the base frame's origin): zero momentum is
``M[:3] q̇̃ = 0``, so ``q̇_b = −X q̇`` with X = M_bb⁻¹ M_bm (``np.linalg.solve``), J* = J_hand [−X; I]
and F = −X[2] (eq. 16). H* and c* are read off the full 6-dof model: for a joint acceleration u
the free base takes ``q̈_b`` and the motors ``τ``, the solution of the 6×6 linear system
``M[:, :3] q̈_b − [0; I] τ = −c − M[:, 3:] u``; so τ = H* u + c* (eq. 1), H* from the right-hand
sides −M[:, 3:] and c* from −c.

Pseudo-inverse. :func:`damped_pinv` by the SVD, σ/(σ² + μ²); :func:`controller_pinv` with the
damping the control law's rule prescribes below σ_min(J*) = ``SINGULAR_SIGMA``.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from envs.rules import SINGULAR_DAMPING, SINGULAR_SIGMA

NV = 6
BASE = slice(0, 3)
ARM = slice(3, 6)
#: The bodies whose centres of mass the tests compare with MuJoCo's (the payload, if any, adds mass at the hand).
ROBOT_BODIES = ("base", "link1", "link2", "link3")
_S = np.array([[0.0, -1.0], [1.0, 0.0]])


def _rot(phi: np.ndarray) -> np.ndarray:
    """[..., 2, 2] rotation matrices by the angles ``phi`` [...] [rad]."""
    c, s = np.cos(phi), np.sin(phi)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def _yaw(quat: np.ndarray, what: str) -> float:
    """The angle [rad] of a quaternion (w, x, y, z) that turns about z only."""
    w, x, y, z = np.asarray(quat, dtype=float)
    if abs(x) > 1e-12 or abs(y) > 1e-12:
        raise ValueError(f"{what} does not turn about z only: {quat}")
    return 2.0 * np.arctan2(z, w)


def _izz(inertia: np.ndarray, iquat: np.ndarray) -> float:
    """The zz entry [kg·m²] of the body-frame inertia R diag(inertia) Rᵀ, R the rotation of ``iquat``."""
    w, x, y, z = np.asarray(iquat, dtype=float) / np.linalg.norm(iquat)
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    return float(R[2] ** 2 @ np.asarray(inertia, dtype=float))


@dataclass(frozen=True)
class _Point:
    """A point's kinematic structure: p = D q̃ + Σ_t R(phi0_t + m_t·q̃) r_t.

    Each r_t is named by its source (an ``MjModel`` field, a row, a sign), so that its value is read from the
    model at every call.
    """

    D: np.ndarray  # [2×6] slide directions (constant)
    masks: np.ndarray  # [T×6] hinge coefficients m_t of each term's frame angle
    phi0: np.ndarray  # [T] constant part of each term's frame angle [rad]
    sources: tuple  # [T] (field, row, sign), e.g. ("body_pos", 3, 1.0), ("jnt_pos", 4, -1.0)


@dataclass(frozen=True)
class Reduction:
    """The zero-momentum quantities at one state (module docstring).

    Attributes:
        M: [6×6] mass matrix; c: [6] Coriolis/centrifugal forces at the state's q̇̃ [N, N·m].
        X: [3×3] M_bb⁻¹ M_bm; Y: [6×3] [−X; I], generalized velocities per joint rate.
        J_hand: [2×6] hand Jacobian; J_star: [2×3] J* [m/rad]; H_star: [3×3] H* [kg·m²];
        c_star: [3] c* [N·m] at the joint rates q̇ with the base at zero momentum; F: [3] attitude row.
    """

    M: np.ndarray
    c: np.ndarray
    X: np.ndarray
    Y: np.ndarray
    J_hand: np.ndarray
    J_star: np.ndarray
    H_star: np.ndarray
    c_star: np.ndarray
    F: np.ndarray


class PlanarReference:
    """The free-floating planar arm of an MJCF model, in NumPy (module docstring).

    Args:
        model: a compiled MJCF whose joints are slides in the plane and hinges about z, in a tree whose
            frames turn about z only, with the slides on frames that no hinge turns (the free base).
        hand_site: the site whose Jacobian is the hand's.
    """

    def __init__(self, model: mujoco.MjModel, hand_site: str = "hand") -> None:
        if model.nv != NV or model.nq != NV:
            raise ValueError(f"expected 6 degrees of freedom, got nq={model.nq}, nv={model.nv}")
        self.model = model
        body_ids = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b): b for b in range(model.nbody)}
        self.robot_bodies = np.array([body_ids[name] for name in ROBOT_BODIES])
        # The structure of every body frame's origin and angle, world first (MuJoCo lists parents first).
        frames: list[tuple[np.ndarray, list, list, np.ndarray, float]] = [
            (np.zeros((2, NV)), [], [], np.zeros(NV), 0.0)]  # (D, term masks, (source, φ0) per term, frame m, frame φ0)
        for b in range(1, model.nbody):
            D, masks, terms, mask, phi0 = frames[model.body_parentid[b]]
            D, masks, terms = D.copy(), list(masks), list(terms)
            masks.append(mask.copy())
            terms.append((("body_pos", b, 1.0), phi0))
            mask, phi0 = mask.copy(), phi0 + _yaw(model.body_quat[b], f"body {b}")
            for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
                dof, axis = model.jnt_dofadr[j], model.jnt_axis[j]
                if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE:
                    if mask.any() or abs(axis[2]) > 1e-12:
                        raise ValueError(f"joint {j}: a slide must move in the plane on a frame no hinge turns")
                    D[:, dof] = _rot(np.array(phi0)) @ axis[:2]
                elif model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE:
                    if abs(axis[0]) > 1e-12 or abs(axis[1]) > 1e-12:
                        raise ValueError(f"joint {j}: a hinge must turn about z")
                    # about its anchor a: origin + R(φ) a − R(φ + q) a
                    masks.append(mask.copy())
                    terms.append((("jnt_pos", j, 1.0), phi0))
                    mask[dof] += np.sign(axis[2])
                    masks.append(mask.copy())
                    terms.append((("jnt_pos", j, -1.0), phi0))
                else:
                    raise ValueError(f"joint {j}: only slides and hinges")
            frames.append((D, masks, terms, mask, phi0))
        self._frames = frames
        self.body_masks = np.array([f[3] for f in frames])  # [nbody×6] ω_b = m_b·q̇̃
        self._coms = [self._point(b, ("body_ipos", b, 1.0)) for b in range(model.nbody)]
        site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, hand_site)
        if site < 0:
            raise ValueError(f"site {hand_site!r} missing")
        self._hand = self._point(int(model.site_bodyid[site]), ("site_pos", site, 1.0))

    def _point(self, body: int, source: tuple) -> _Point:
        D, masks, terms, mask, phi0 = self._frames[body]
        masks = masks + [mask]
        terms = terms + [(source, phi0)]
        return _Point(D=D, masks=np.array(masks).reshape(-1, NV), phi0=np.array([t[1] for t in terms]),
                      sources=tuple(t[0] for t in terms))

    # ------------------------------------------------------------------ kinematics
    def _offsets(self, point: _Point) -> np.ndarray:
        """[T×2] the terms' constant vectors r_t [m], read from the model now."""
        return np.array([sign * getattr(self.model, name)[index][:2] for name, index, sign in point.sources])

    def _kinematics(self, point: _Point, qpos: np.ndarray, order: int) -> tuple:
        """(p [2], J [2×6], ∂J/∂q̃ [6(k)×2×6(j)] if order ≥ 2) of a point at qpos [6]."""
        rotated = np.einsum("tij,tj->ti", _rot(point.phi0 + point.masks @ qpos), self._offsets(point))  # [T×2]
        p = point.D @ qpos + rotated.sum(0)
        J = point.D + np.einsum("ij,tj,tk->ik", _S, rotated, point.masks)
        if order < 2:
            return p, J
        dJ = -np.einsum("ti,tj,tk->kij", rotated, point.masks, point.masks)
        return p, J, dJ

    def com_positions(self, qpos: np.ndarray) -> np.ndarray:
        """[nbody×2] every body's centre of mass [m] (row 0, the world, is 0)."""
        return np.array([self._kinematics(c, qpos, 1)[0] for c in self._coms])

    def com_jacobians(self, qpos: np.ndarray) -> np.ndarray:
        """[nbody×2×6] the centre-of-mass Jacobians (linear, in-plane rows)."""
        return np.array([self._kinematics(c, qpos, 1)[1] for c in self._coms])

    def hand(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position [2] [m], Jacobian [2×6], ∂J/∂q̃_k [6×2×6]) of the hand site."""
        return self._kinematics(self._hand, np.asarray(qpos, dtype=float), 2)

    def system_com(self, qpos: np.ndarray) -> np.ndarray:
        """[2] the centre of mass of the whole system [m]."""
        masses = self.model.body_mass
        return masses @ self.com_positions(qpos) / masses.sum()

    def momentum(self, qpos: np.ndarray, qvel: np.ndarray) -> tuple[np.ndarray, float]:
        """(linear momentum [2] [kg·m/s], angular momentum about the system's centre of mass [kg·m²/s])."""
        qpos, qvel = np.asarray(qpos, dtype=float), np.asarray(qvel, dtype=float)
        masses, inertias = self.model.body_mass, self._inertias()
        r = self.com_positions(qpos) - self.system_com(qpos)
        v = self.com_jacobians(qpos) @ qvel
        P = masses @ v
        L = float(masses @ (r[:, 0] * v[:, 1] - r[:, 1] * v[:, 0]) + inertias @ (self.body_masks @ qvel))
        return P, L

    def _inertias(self) -> np.ndarray:
        """[nbody] z inertias about the centres of mass [kg·m²]."""
        m = self.model
        return np.array([_izz(m.body_inertia[b], m.body_iquat[b]) for b in range(m.nbody)])

    # ------------------------------------------------------------------ dynamics
    def mass_matrix(self, qpos: np.ndarray, derivative: bool = False):
        """M [6×6] (and ∂M/∂q̃_k [6(k)×6×6] if ``derivative``) at qpos [6]."""
        qpos = np.asarray(qpos, dtype=float)
        masses, inertias, W = self.model.body_mass, self._inertias(), self.body_masks
        M = np.einsum("b,bj,bk->jk", inertias, W, W)
        dM = np.zeros((NV, NV, NV))
        for b, com in enumerate(self._coms):
            _, J, dJ = self._kinematics(com, qpos, 2)
            M += masses[b] * J.T @ J
            half = masses[b] * np.einsum("kij,il->kjl", dJ, J)
            dM += half + half.transpose(0, 2, 1)
        return (M, dM) if derivative else M

    def bias(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """c [6] (Coriolis and centrifugal forces) by the Christoffel symbols of ∂M/∂q̃."""
        _, dM = self.mass_matrix(qpos, derivative=True)  # dM[k, i, j] = ∂M_ij/∂q̃_k
        gamma = 0.5 * (dM.transpose(1, 2, 0) + dM.transpose(1, 0, 2) - dM)  # Γ[i, j, k]
        qvel = np.asarray(qvel, dtype=float)
        return np.einsum("ijk,j,k->i", gamma, qvel, qvel)

    def accelerations(self, qpos: np.ndarray, qvel: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q̈̃ [6] under arm torques τ [3] [N·m] and no force on the base."""
        force = np.zeros(NV)
        force[ARM] = tau
        return np.linalg.solve(self.mass_matrix(qpos), force - self.bias(qpos, qvel))

    # ------------------------------------------------------------------ zero momentum
    def zero_momentum_velocity(self, qpos: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """q̇̃ [6] with joint rates q̇ [3] and the base at zero momentum."""
        M = self.mass_matrix(qpos)
        return np.r_[-np.linalg.solve(M[BASE, BASE], M[BASE, ARM] @ qdot), qdot]

    def reduction(self, qpos: np.ndarray, qdot: np.ndarray) -> Reduction:
        """J*, H*, c*, F at qpos [6] and joint rates q̇ [3] (the base's rates follow from zero momentum)."""
        qpos, qdot = np.asarray(qpos, dtype=float), np.asarray(qdot, dtype=float)
        M = self.mass_matrix(qpos)
        X = np.linalg.solve(M[BASE, BASE], M[BASE, ARM])
        Y = np.vstack([-X, np.eye(3)])
        c = self.bias(qpos, Y @ qdot)
        _, J_hand, _ = self.hand(qpos)
        # unknowns (q̈_b, τ): M[:, :3] q̈_b − [0; I] τ = −c − M[:, 3:] u
        A = np.hstack([M[:, BASE], -np.vstack([np.zeros((3, 3)), np.eye(3)])])
        solved = np.linalg.solve(A, np.column_stack([-M[:, ARM], -c]))
        return Reduction(M=M, c=c, X=X, Y=Y, J_hand=J_hand, J_star=J_hand @ Y, H_star=solved[3:, :3],
                         c_star=solved[3:, 3], F=-X[2])


def damped_pinv(A: np.ndarray, damping: float) -> np.ndarray:
    """The damped least-squares inverse V diag(σ/(σ² + μ²)) Uᵀ [n×m] of A [m×n], by the SVD (μ = ``damping``)."""
    U, sigma, Vt = np.linalg.svd(np.asarray(A, dtype=float), full_matrices=False)
    return (Vt.T * (sigma / (sigma**2 + float(damping) ** 2))) @ U.T


def controller_damping(J_star: np.ndarray) -> float:
    """μ [m/rad] of the control law's J*⁺: 0 above σ_min = ``SINGULAR_SIGMA``, below it
    μ² = (1 − σ_min²/SINGULAR_SIGMA²)·SINGULAR_DAMPING² (``envs.rules``)."""
    sigma = np.linalg.svd(J_star, compute_uv=False)[-1]
    if sigma >= SINGULAR_SIGMA:
        return 0.0
    return float(np.sqrt((1.0 - sigma**2 / SINGULAR_SIGMA**2) * SINGULAR_DAMPING**2))


def controller_pinv(J_star: np.ndarray) -> np.ndarray:
    """J*⁺ [3×2] as the control law damps it (:func:`controller_damping`), by the SVD."""
    return damped_pinv(J_star, controller_damping(J_star))
