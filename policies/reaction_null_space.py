"""Reaction null-space control: use the redundancy to keep the base from rotating.

Not from the paper: a local baseline added because it explains what the off-line optimum
does. With a 2000 kg·m² base, most of the pseudo-inverse's torque goes into the joint-1
reaction that spins the base (about 15° on the reference task); the optimum keeps the base
almost still. The base attitude rate is q̇0 = F q̇ (eq. 16); with q̇ = J*⁺v_d + s·n it is
zero for s = −F J*⁺ v_d / (F n). Damped and bounded:

    s = −gain · (F J*⁺ v_d)(F n) / ((F n)² + μ²),   |s| ≤ s_max,

with n the unit null vector of J* (``policies.compiled.reaction_null_speed``, the one definition the
twin's starts use too, :meth:`ReactionNullSpace.twin_speeds`). Where F n → 0 the null motion cannot cancel the
reaction, and the damping lets the base turn instead of demanding unbounded speed.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from policies import compiled
from policies.base import Policy

if TYPE_CHECKING:
    from envs.twin import Twin


class ReactionNullSpace(Policy):
    """Zero base rotation through the null space (damped, speed-limited).

    The default gains come from ``python -m studies.tune_gains`` on validation seeds 0–19 (never on evaluation seeds).

    Args:
        gain: fraction of the base rate to cancel, in (0, 1].
        damping: μ on F·n [unitless, F n is rad per rad].
        max_speed: bound on the null speed s [rad/s].
    """

    name = "rns"

    def __init__(self, gain: float = 1.0, damping: float = 0.05, max_speed: float = 0.4) -> None:
        super().__init__()
        for label, value in (("gain", gain), ("damping", damping), ("max_speed", max_speed)):
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"{label} must be positive and finite, got {value!r}")
        self.gain, self.damping, self.max_speed = float(gain), float(damping), float(max_speed)

    def null_speed(self) -> float:
        """s [rad/s] along the unit null vector at the bound env's state."""
        env = self._bound_env()
        vdx, vdy = env.desired_hand_velocity().tolist()
        return compiled.reaction_null_speed(env.kernel_terms(), float(env.data.qpos[2]), vdx, vdy, self.gain,
                                            self.damping, self.max_speed)

    def _action(self, observation: np.ndarray) -> np.ndarray:
        env = self._bound_env()
        return self.null_speed() * env.null_vector() / env.settings.nu_max

    def twin_speeds(self, twin: Twin, tasks: np.ndarray, states: np.ndarray | None = None) -> np.ndarray:
        """The null speeds [B × n_steps] (rad/s) this law commands along its own episodes on ``twin``, from
        ``states`` [B] (default: the tasks' starts; copied, not changed)."""
        states = twin.reset(tasks) if states is None else states.copy()
        speeds = np.zeros((len(tasks), twin.n_steps))
        compiled.rollout_reaction_null_space(twin.chain, twin.loop, tasks, states, self.gain, self.damping,
                                             self.max_speed, speeds)
        return speeds
