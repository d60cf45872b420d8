"""The MuJoCo env's inner loop: the paper's computed-torque control (§3, eqs. 22–29), one agent step of ticks.

Each control tick the compiled kernel (``envs.kernel.tick.control_tick``) reads MuJoCo's state (qpos,
qvel), computes J*, H*, c* of the controller's model at it, sets ``data.ctrl`` to the torque held
for the next ``control_dt`` and advances the desired joint trajectory; MuJoCo then integrates the
plant (``mj_step``) and stays the truth: the torque counted is MuJoCo's ``actuator_force``.

* desired hand velocity v_d = ṗ_ref + K_e (p_ref − p);
* desired joint rate w = J*⁺ v_d + (I − J*⁺J*) ν (eqs. 22/27), ν the agent's null-space joint
  velocity, ramping linearly over the step from the previous action's;
* q̇_d is piecewise linear between ticks: q̈_d = (w − q̇_d)/Δt reaches w at the end of the tick, and
  q_d is its exact integral (Step 2);
* u = q̈_d + K_v (q̇_d − q̇) + K_p (q_d − q) (eqs. 26/29) and τ = H* u + c* (eqs. 24/28), which makes
  q̈ = u (eq. 25) with the base free.
"""

from __future__ import annotations

import ctypes
import glob
import os
from dataclasses import dataclass

import mujoco
import numpy as np

from envs import estimator as payload_estimator
from envs import kernel
from envs.kernel.layout import L_N_TICKS


def mj_step_address() -> int | None:
    """The address of MuJoCo's C ``mj_step`` in the library the ``mujoco`` package loaded, or None
    where it cannot be found (then the controller loops in Python)."""
    folder = os.path.dirname(mujoco.__file__)
    for pattern in ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll"):
        for path in sorted(glob.glob(os.path.join(folder, pattern))):
            try:
                return ctypes.cast(ctypes.CDLL(path).mj_step, ctypes.c_void_p).value
            except (OSError, AttributeError):
                continue
    return None


_MJ_STEP = mj_step_address()


@dataclass
class StepOutcome:
    """What one agent step of ticks did.

    Attributes:
        torque: ∫Σ|τᵢ|dt [N·m·s] of MuJoCo's applied torque; torque_l2: ∫‖τ‖₂dt [N·m·s].
        max_error: the largest hand error at the ticks' ends [m]; error: the last one [m].
        diverged: a non-finite state, a MuJoCo warning (it resets an unstable simulation) or a hand
            error past ``divergence_error`` stopped the step at that tick.
        peak_torque: the largest |τᵢ| MuJoCo applied over the step's ticks [N·m].
        saturated_ticks: the ticks with a joint at its torque limit (|τᵢ| = ``torque_limit``).
        ticks: the ticks MuJoCo integrated (n_ticks, fewer where the step diverged).
    """

    torque: float
    torque_l2: float
    max_error: float
    error: float
    diverged: bool
    peak_torque: float = 0.0
    saturated_ticks: int = 0
    ticks: int = 0


class ComputedTorqueController:
    """The inner loop of ``SpaceManipulator-v0`` on one ``MjData``.

    Args:
        model, data: the plant MuJoCo integrates.
        chain: the controller's model of the robot, ``envs.kernel.chain_model`` constants
            [MODEL_SIZE] (the plant's own unless the controller is told otherwise).
        loop: the loop's settings, ``envs.kernel.loop_vector``.
        n_substeps: MuJoCo steps per control tick.
        compiled: run the step's ticks and MuJoCo's steps in one compiled call
            (``envs.kernel.tick.run_control_step``, MuJoCo's own C ``mj_step``); False, or where MuJoCo's
            library or its objects' addresses cannot be found: a Python loop of the same calls.
        estimator: an ``envs.estimator.PayloadEstimator`` that measures MuJoCo's state at the end of
            every tick (the same compiled step, with the estimator's arrays), or None.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, chain: np.ndarray, loop: np.ndarray,
                 n_substeps: int, compiled: bool = True,
                 estimator: payload_estimator.PayloadEstimator | None = None) -> None:
        self.model, self.data = model, data
        self.chain, self.loop = chain, loop
        self.estimator = estimator
        self.n_substeps = int(n_substeps)
        self.n_ticks = int(loop[L_N_TICKS])
        # the compiled step's estimator arguments when there is no estimator: no noise rows, no estimate
        self._no_estimate = (np.zeros(kernel.MODEL_SIZE), np.zeros(1, dtype=payload_estimator.ESTIMATE_DTYPE),
                             np.zeros((0, payload_estimator.N_VELOCITIES)), 0.0)
        self.state = np.zeros(1, dtype=kernel.CONTROL_DTYPE)
        self._scratch = np.zeros(kernel.T_VALUES)
        # views into data: they follow every mj_step
        self._arrays = (data.qpos, data.qvel, data.ctrl, data.actuator_force, data.warning.number)
        addresses = (_MJ_STEP, getattr(model, "_address", None), getattr(data, "_address", None))
        self._addresses = addresses if compiled and None not in addresses else None

    @property
    def q_d(self) -> np.ndarray:
        """[3] desired joint angles [rad]."""
        return self.state["q_d"][0].copy()

    @property
    def qdot_d(self) -> np.ndarray:
        """[3] desired joint rates [rad/s]."""
        return self.state["qdot_d"][0].copy()

    def reset(self, start: np.ndarray, delta: np.ndarray) -> None:
        """Start a trajectory at rest at the current joint angles, for the line start → start + delta [m]."""
        self.state[0] = 0
        self.state["q_d"][0] = self.data.qpos[3:]
        self.state["start"][0] = start
        self.state["delta"][0] = delta

    def run_step(self, step: int, nu: np.ndarray) -> StepOutcome:
        """One agent step: ν ramps from the previous step's to ``nu`` [3, rad/s] over the ticks."""
        qpos, qvel, ctrl, force, warnings = self._arrays
        chain, loop, state, scratch, est = self.chain, self.loop, self.state, self._scratch, self.estimator
        noise = None if est is None else est.noise(self.n_ticks)
        if self._addresses is not None:
            estimating = self._no_estimate if est is None else (est.nominal, est.state, noise, est.sigma)
            ok = kernel.run_control_step(chain, loop, state, qpos, qvel, ctrl, force, warnings, scratch,
                                         *self._addresses, self.n_substeps, step, nu, *estimating)
        else:
            ok = self._python_step(step, nu, noise)
        c = state[0]
        return StepOutcome(float(c["torque"]), float(c["torque_l2"]), float(c["max_error"]), float(c["error"]),
                           not ok, float(c["peak"]), int(c["saturated"]), int(c["ticks"]))

    def run_torque_step(self, step: int, tau: np.ndarray) -> StepOutcome:
        """One agent step of the ``torque`` action mode: ``tau`` [3, N·m] held over the ticks, open loop
        (``envs.kernel.tick.run_torque_step``); the same bookkeeping as :meth:`run_step`."""
        qpos, qvel, ctrl, force, warnings = self._arrays
        chain, loop, state = self.chain, self.loop, self.state
        if self._addresses is not None:
            ok = kernel.run_torque_step(chain, loop, state, qpos, qvel, ctrl, force, warnings, *self._addresses,
                                        self.n_substeps, step, tau)
        else:
            kernel.begin_control_step(state, step, state[0]["nu_new"], warnings)
            ok = True
            for i in range(self.n_ticks + 1):
                if not kernel.torque_tick(chain, loop, state, i, tau, qpos, qvel, ctrl, force, warnings):
                    ok = False
                    break
                if i < self.n_ticks:
                    mujoco.mj_step(self.model, self.data, self.n_substeps)
        c = state[0]
        return StepOutcome(float(c["torque"]), float(c["torque_l2"]), float(c["max_error"]), float(c["error"]),
                           not ok, float(c["peak"]), int(c["saturated"]), int(c["ticks"]))

    def _python_step(self, step: int, nu: np.ndarray, noise: np.ndarray | None = None) -> bool:
        """:meth:`run_step`'s ticks as a Python loop of ``kernel.control_tick`` and ``mujoco.mj_step`` (and the
        estimator's tick, with its ``noise`` [n_ticks × 6])."""
        qpos, qvel, ctrl, force, warnings = self._arrays
        tick, chain, loop, state, scratch = kernel.control_tick, self.chain, self.loop, self.state, self._scratch
        mj_step, model, data, n_sub, n_ticks = mujoco.mj_step, self.model, self.data, self.n_substeps, self.n_ticks
        kernel.begin_control_step(state, step, nu, warnings)
        for i in range(n_ticks + 1):
            if not tick(chain, loop, state, i, qpos, qvel, ctrl, force, warnings, scratch):
                return False
            if i > 0 and noise is not None:
                self.estimator.observe(qpos, qvel, noise[i - 1], payload_estimator.reference_velocity(loop, state, i))
            if i < n_ticks:
                mj_step(model, data, n_sub)
        return True
