"""Textbook formulas the tests check the fast paths against (test helpers, not production code)."""

from __future__ import annotations

import mujoco
import numpy as np

from envs.dynamics import FreeFloatingDynamics

_HINGE_JOINTS = np.arange(2, 6)  # base_yaw, q1, q2, q3
_MAX_JK = np.maximum.outer(np.arange(4), np.arange(4))


def jacobian_derivatives(dynamics: FreeFloatingDynamics, data: mujoco.MjData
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
