"""One computed-torque tick: the paper's control algorithm (§3, eqs. 22–29) for one control period.

Each tick reads the forwarded MuJoCo state, sets ``data.ctrl`` to the joint torque τ it
holds for the next ``dt`` seconds, and advances the desired joint trajectory:

* desired hand velocity v_d = ṗ_ref + K_e (p_ref − p);
* desired joint rate w = J*⁺ v_d + (I − J*⁺J*) ν (eqs. 22/27), ν the agent's
  null-space joint velocity;
* q̇_d is piecewise linear between ticks: q̈_d = (w − q̇_d)/Δt reaches w at the end of
  the tick, and q_d is its exact integral (Step 2);
* u = q̈_d + K_v (q̇_d − q̇) + K_p (q_d − q) (eqs. 26/29) and τ = H* u + c*
  (eqs. 24/28), which makes q̈ = u (eq. 25) with the base free.

The arithmetic runs on Python floats: on 3-vectors a numpy call costs more than the
arithmetic it does, and the tick runs 200 times per simulated second.
"""

from __future__ import annotations

from typing import Sequence

import mujoco

from envs.dynamics import FreeFloatingDynamics, pseudo_inverse


class ComputedTorqueController:
    """The inner loop of ``SpaceManipulator-v0``; :meth:`tick` is one control period.

    Args:
        data: the simulation it reads and actuates (``data.ctrl`` [3], N·m).
        dynamics: J*, H*, c* of the same model.
        k_e: Cartesian feedback gain K_e [1/s].
        k_p, k_v: joint PD gains K_p [1/s²], K_v [1/s].
        dt: control period Δt [s]; τ is held constant over it.

    Attributes:
        q_d: [3] desired joint angles [rad].
        qdot_d: [3] desired joint rates [rad/s].
    """

    def __init__(self, data: mujoco.MjData, dynamics: FreeFloatingDynamics, k_e: float, k_p: float, k_v: float,
                 dt: float) -> None:
        self.data = data
        self.dynamics = dynamics
        self.k_e, self.k_p, self.k_v, self.dt = float(k_e), float(k_p), float(k_v), float(dt)
        # Views into data: they follow every mj_step / mj_forward.
        self._q, self._qdot, self._ctrl = data.qpos[3:], data.qvel[3:], data.ctrl
        self._hand = data.site_xpos[dynamics.hand_site]
        self._reduced = dynamics.reduced
        self.q_d = [0.0, 0.0, 0.0]
        self.qdot_d = [0.0, 0.0, 0.0]

    def reset(self) -> None:
        """Start a trajectory at rest at the current joint angles."""
        self.q_d = self._q.tolist()
        self.qdot_d = [0.0, 0.0, 0.0]

    def tick(self, nu: Sequence[float], reference: Sequence[float]) -> None:
        """Set ``data.ctrl`` for the next period and advance (q_d, q̇_d) over it.

        Args:
            nu: [3] null-space joint velocity ν [rad/s] for this tick.
            reference: (x, y, ẋ, ẏ) of the hand reference now [m, m/s].
        """
        k_e, k_p, k_v, dt = self.k_e, self.k_p, self.k_v, self.dt
        rx, ry, vx, vy = reference
        hx, hy, _ = self._hand.tolist()
        vdx, vdy = vx + k_e * (rx - hx), vy + k_e * (ry - hy)  # v_d = ṗ_ref + K_e (p_ref − p)
        _, _, J_star, H_star, c_star = self._reduced(self.data)
        (p00, p01), (p10, p11), (p20, p21) = pseudo_inverse(J_star)[0]
        n0, n1, n2 = nu
        (j00, j01, j02), (j10, j11, j12) = J_star
        # eq. 22 with ν as the null-space term: J*⁺v_d + (I − J*⁺J*)ν = J*⁺(v_d − J*ν) + ν
        ex = vdx - (j00 * n0 + j01 * n1 + j02 * n2)
        ey = vdy - (j10 * n0 + j11 * n1 + j12 * n2)
        w0, w1, w2 = p00 * ex + p01 * ey + n0, p10 * ex + p11 * ey + n1, p20 * ex + p21 * ey + n2
        d0, d1, d2 = self.qdot_d
        a0, a1, a2 = (w0 - d0) / dt, (w1 - d1) / dt, (w2 - d2) / dt  # q̈_d: q̇_d reaches w at the tick's end
        e0, e1, e2 = self.q_d
        q0, q1, q2 = self._q.tolist()
        v0, v1, v2 = self._qdot.tolist()
        u0 = a0 + k_v * (d0 - v0) + k_p * (e0 - q0)  # eq. 26
        u1 = a1 + k_v * (d1 - v1) + k_p * (e1 - q1)
        u2 = a2 + k_v * (d2 - v2) + k_p * (e2 - q2)
        (h00, h01, h02), (h10, h11, h12), (h20, h21, h22) = H_star
        c0, c1, c2 = c_star
        ctrl = self._ctrl
        ctrl[0] = h00 * u0 + h01 * u1 + h02 * u2 + c0  # eq. 24: τ = H* u + c*
        ctrl[1] = h10 * u0 + h11 * u1 + h12 * u2 + c1
        ctrl[2] = h20 * u0 + h21 * u1 + h22 * u2 + c2
        dt2 = dt**2
        self.q_d = [e0 + d0 * dt + 0.5 * a0 * dt2, e1 + d1 * dt + 0.5 * a1 * dt2,
                    e2 + d2 * dt + 0.5 * a2 * dt2]  # exact integral of the linear q̇_d
        self.qdot_d = [w0, w1, w2]
