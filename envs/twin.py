"""The twin: ``SpaceManipulator-v0``'s closed loop stepped by the compiled kernel without MuJoCo, batched.

MuJoCo is the truth; this is a tool. The twin runs B tasks at once under *ideal tracking*: the
joints follow q_d exactly, the base follows momentum conservation (q̇0 = F q̇, eq. 16), and each
control tick's torque is τ = H*(q) q̈_d + c*(q, q̇_d) (eq. 24 with u = q̈_d), with everything else
as in the env: the ν ramp within an agent step, v_d = ṗ_ref + K_e(p_ref − p), eq. 22's damped
J*⁺, q̈_d = (w − q̇_d)/Δt_c, q_d the exact integral of the piecewise-linear q̇_d, the success and
divergence rules (``envs.rules``). The equations are the kernel's (``envs.kernel.twin_step``), the
same the env's controller computes; tests keep the twin within 1e-3 of the env's
``episode_torque``. Under a ``torque_limit`` the twin saturates τ as the env's controller does but keeps
ideal tracking, which a saturated plant does not have: where τ saturates the twin is not the env (pinv on
the reference task at 24 N·m: 184.1 N·m·s on the twin, 457.6 N·m·s and a failure in MuJoCo).

States and tasks are NumPy record arrays (``envs.kernel.STATE_DTYPE``, ``TASK_DTYPE``), one row per
task, advanced in place by the kernel::

    twin = Twin()                                   # the default env settings and the bundled MJCF
    tasks = twin.tasks_from_seeds([None, 3, 17])    # the reference task and random tasks 3 and 17
    out = twin.rollout(tasks, speeds)               # null-speed profiles [3 × n_steps], rad/s
    f, g, _ = twin.objective(tasks, basis, coefficients, weights)   # and the exact gradient

Shapes in the docstrings: B rows; angles [rad], lengths [m], times [s], torques [N·m·s].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from envs import kernel, rules
from envs.dynamics import chain_constants, robot_parameters
from envs.settings import EnvSettings, action_size
from envs.tasks import seeded_task


@dataclass
class Outcome:
    """Episodes' ends, per task ([B] arrays; torques [N·m·s], errors [m]).

    ``torque`` is the env's ``episode_torque``; ``smooth_torque`` its differentiable stand-in.
    """

    torque: np.ndarray
    smooth_torque: np.ndarray
    final_error: np.ndarray
    max_error: np.ndarray
    diverged: np.ndarray
    success: np.ndarray
    states: np.ndarray


@dataclass
class StepResult:
    """What one agent step did, per row ([B] arrays): ∫Σ|τ|dt and its smooth stand-in [N·m·s], the
    largest and the last hand error [m], and the last tick's τ [B × 3, N·m]."""

    torque: np.ndarray
    smooth_torque: np.ndarray
    max_error: np.ndarray
    error: np.ndarray
    tau: np.ndarray


class Twin:
    """B closed loops of ``SpaceManipulator-v0`` on the kernel (see the module docstring).

    Args:
        settings: the env settings (default: the env's defaults); the MJCF is ``settings.xml_file``.
        chain: the robot's constants (``envs.kernel.chain_model``), copied; default: the MJCF's with
            ``settings.payload_mass`` at the hand (the twin tracks ideally, so it has no controller model of its
            own, and no per-episode mass ratios: pass their chain).
        model: the compiled MJCF, if already at hand (else compiled from ``settings.xml_file``).
    """

    def __init__(self, settings: EnvSettings | None = None, chain: np.ndarray | None = None,
                 model: mujoco.MjModel | None = None) -> None:
        self.settings = settings or EnvSettings()
        if model is None:
            from envs.space_manipulator import compile_plant

            model = compile_plant(self.settings.xml_file)
        self.model = model
        self.params = robot_parameters(model)
        self.chain = chain_constants(model, self.settings.payload_mass) if chain is None else np.array(chain, float)
        self.loop = kernel.loop_vector(self.settings)
        self.mount = np.array(model.body_pos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "link1"), :2])

    @classmethod
    def from_env(cls, env: Any) -> "Twin":
        """The twin of an env: its settings and its controller's model of the robot."""
        base = getattr(env, "unwrapped", env)
        return cls(base.settings, base.controller_model, base.model)

    def with_tick(self, control_dt: float) -> "Twin":
        """The same twin with a control tick of about ``control_dt`` [s] (``EnvSettings.with_tick``)."""
        return Twin(self.settings.with_tick(control_dt), self.chain, self.model)

    def with_action_mode(self, action_mode: str) -> "Twin":
        """The same twin in another ``action_mode`` (e.g. ``"null_speed"`` for a null-speed law in a ``path`` twin:
        a zero path action is that mode exactly)."""
        return Twin(self.settings.replace(action_mode=action_mode), self.chain, self.model)

    def with_chain(self, chain: np.ndarray) -> "Twin":
        """The same twin with another model of the robot (e.g. a new payload estimate), [MODEL_SIZE]."""
        return Twin(self.settings, chain, self.model)

    @property
    def n_steps(self) -> int:
        return self.settings.n_steps

    # ------------------------------------------------------------------ tasks, states
    def tasks(self, q_start: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Tasks [B] from start configurations [B×3] and targets [B×2] (base at the origin, attitude 0)."""
        q = np.asarray(q_start, dtype=float).reshape(-1, 3)
        tasks = np.zeros(len(q), dtype=kernel.TASK_DTYPE)
        tasks["q_start"] = q
        for i, (q1, q2, q3) in enumerate(q):
            tasks["start"][i] = kernel.hand_from_base(self.chain, 0.0, 0.0, 0.0, q1, q2, q3)
            tasks["com"][i] = kernel.com_from_base(self.chain, 0.0, 0.0, 0.0, q1, q2, q3)
        tasks["delta"] = np.asarray(target, dtype=float).reshape(-1, 2) - tasks["start"]
        return tasks

    def tasks_from_seeds(self, seeds: list[int | None]) -> np.ndarray:
        """The env's own task draws [B]: ``reset(seed=s)`` of ``task="random"`` (None: the reference task)."""
        drawn = [seeded_task(None if s is None else int(s), self.mount, self.params.link_lengths,
                             self.settings.reach_margin) for s in seeds]
        tasks = self.tasks(np.array([d.q0 for d in drawn]).reshape(-1, 3), np.zeros((len(drawn), 2)))
        tasks["delta"] = np.array([d.displacement for d in drawn]).reshape(-1, 2)
        return tasks

    def reset(self, tasks: np.ndarray) -> np.ndarray:
        """States [B] at rest at the tasks' start (as ``env.reset``)."""
        states = np.zeros(len(tasks), dtype=kernel.STATE_DTYPE)
        states["q"] = tasks["q_start"]
        states["alive"] = True
        return states

    def state_from_env(self, env: Any) -> tuple[np.ndarray, np.ndarray]:
        """The twin of a MuJoCo env's current closed loop, mid-episode too: (state [1], task [1]).

        Takes the controller's q_d, q̇_d and previous ν, MuJoCo's base attitude and the system's
        centre of mass, and the episode's torque and largest error so far. The centre of mass is
        MuJoCo's when this twin's chain is the plant's; otherwise the chain's own at the measured base
        pose and joints, so that the twin's hand is the measured one (a controller knows no more).
        """
        base = getattr(env, "unwrapped", env)
        task = base.task_record()
        if np.array_equal(self.chain, base.plant_chain):
            task["com"] = base.data.subtree_com[base.base_body, :2]
        else:
            task["com"] = kernel.com_from_base(self.chain, *base.data.qpos[:6].tolist())
        state = np.zeros(1, dtype=kernel.STATE_DTYPE)
        state["q"], state["qd"] = base.controller.q_d, base.controller.qdot_d
        state["q0"], state["nu"], state["step"] = base.data.qpos[2], base.nu_prev, base.step_count
        state["torque"], state["max_error"] = base.episode_torque, base.max_hand_error
        state["error"] = base.hand_error()
        state["alive"] = True
        state["z"], state["zrate"] = base.controller.state["z"][0], base.controller.state["zrate_new"][0]
        return state, task

    # ------------------------------------------------------------------------ steps
    @property
    def action_size(self) -> int:
        """The env action's size: 3, and the path action's components in the ``path`` modes."""
        return action_size(self.settings.action_mode)

    @property
    def obs_size(self) -> int:
        """The env observation's size: 31, and the ``path`` modes' four (``envs.kernel.path``)."""
        return rules.observation_size(self.settings.action_mode)

    @property
    def channels(self) -> int:
        """A profile's channels (``envs.kernel.profile_action``): the null speed, and the path action's components."""
        return self.action_size - 2

    def step(self, states: np.ndarray, tasks: np.ndarray, actions: np.ndarray,
             rows: np.ndarray | None = None) -> StepResult:
        """One agent step of every row (or of ``rows`` [B] bool) with env actions [B × action_size] (ν/ν_max and, in
        the ``path`` modes, the path action; clipped to [−1, 1] as the env does), in place. Rows whose episode has
        ended stay as they are. Null-space actions [B×3] in a ``path`` mode have a zero path action (the card mode's
        step, as in the env)."""
        actions = np.clip(np.asarray(actions, dtype=float).reshape(len(states), -1), -1.0, 1.0)
        if actions.shape[1] not in (3, self.action_size):
            raise ValueError(f"actions must be [B × 3] or [B × {self.action_size}], got {actions.shape}")
        nu = np.zeros((len(actions), 5))
        nu[:, :3] = self.settings.nu_max * actions[:, :3]
        nu[:, 3:actions.shape[1]] = actions[:, 3:]
        rows = np.ones(len(states), dtype=bool) if rows is None else np.asarray(rows, dtype=bool)
        out = np.zeros((len(states), kernel.S_SIZE))
        kernel.step_rows(self.chain, self.loop, tasks, states, nu, rows, out)
        return StepResult(torque=out[:, kernel.S_TORQUE], smooth_torque=out[:, kernel.S_SMOOTH],
                          max_error=out[:, kernel.S_MAX_ERROR], error=out[:, kernel.S_ERROR],
                          tau=out[:, kernel.S_TAU:kernel.S_TAU + 3])

    def done(self, states: np.ndarray) -> np.ndarray:
        """[B] bool: the row's episode has ended (time up or diverged)."""
        return (states["step"] >= self.n_steps) | ~states["alive"]

    def success(self, states: np.ndarray) -> np.ndarray:
        """[B] bool: the env's success rule (``envs.rules.is_success``) at the rows' ends."""
        s = self.settings
        return (states["alive"] & (states["step"] >= self.n_steps) & (states["error"] < s.success_final_error)
                & (states["max_error"] <= s.success_max_error))

    def outcome(self, states: np.ndarray) -> Outcome:
        """The episodes' ends of finished ``states``."""
        return Outcome(torque=states["torque"].copy(), smooth_torque=states["smooth"].copy(),
                       final_error=states["error"].copy(), max_error=states["max_error"].copy(),
                       diverged=~states["alive"], success=self.success(states), states=states)

    def observe(self, states: np.ndarray, tasks: np.ndarray, prev_actions: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
        """(the env's 31 observations [B×31] float64 (35 in the ``path`` modes), |δ| [B] rad) of twin states; ``prev_actions``
        [B×3] defaults to the states' previous ν / ν_max."""
        prev = states["nu"] / self.settings.nu_max if prev_actions is None else np.asarray(prev_actions, float)
        obs, deviation = np.zeros((len(states), self.obs_size)), np.zeros(len(states))
        kernel.observe_rows(self.chain, self.loop, tasks, states, np.ascontiguousarray(prev, dtype=float), obs,
                            deviation)
        return obs, deviation

    # ------------------------------------------------------------------------ episodes
    def rollout(self, tasks: np.ndarray, speeds: np.ndarray, states: np.ndarray | None = None) -> Outcome:
        """Every row's episode to its end, replaying null-speed profiles ``speeds`` [B × n_steps]
        (rad/s, one per agent step: action_k = s_k n(q_k)/ν_max, as ``NullProfilePolicy``), or in the ``path``
        modes profiles [B × n_steps × channels] with the path action after the null speed."""
        states = self.reset(tasks) if states is None else states
        speeds = self._profiles(speeds, len(tasks))
        kernel.rollout_profiles(self.chain, self.loop, tasks, states, speeds)
        return self.outcome(states)

    def objective(self, tasks: np.ndarray, basis: np.ndarray, coefficients: np.ndarray, weights: np.ndarray,
                  states: np.ndarray | None = None, gradient: bool = True, offsets: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        """The solver's objective (``envs.kernel.profile_objective``) of profiles s = offsets + basis @ coefficients.

        Args:
            tasks: [B]; basis: [n_steps × P]; coefficients: [B × P] [rad/s], or [B × P·C] for C channels
                (``envs.kernel.profile_objective``'s layout, coefficient p of channel c at p·C + c); weights: [3].
            states: start states [B] (default: the tasks' starts); copied, not changed.
            gradient: also the exact gradient [B × P] (forward mode).
            offsets: [B × n_steps] or [n_steps] null speeds [rad/s] the family is added to (default 0); with
                C channels [B × n_steps × C] or [n_steps × C].

        Returns:
            f [B] (+∞ where the row diverges), the gradient or None, and the final states [B].
        """
        states = self.reset(tasks) if states is None else states.copy()
        coefficients = np.ascontiguousarray(coefficients, dtype=float).reshape(len(tasks), -1)
        f = np.zeros(len(tasks))
        g = np.zeros(coefficients.shape if gradient else (len(tasks), 0))
        channels = coefficients.shape[1] // np.shape(basis)[1]
        if channels * np.shape(basis)[1] != coefficients.shape[1] or channels > self.channels:
            raise ValueError(f"coefficients [B × {coefficients.shape[1]}] are not P·C for the basis' P = "
                             f"{np.shape(basis)[1]} and at most {self.channels} channels")
        offsets = np.zeros((self.n_steps, channels)) if offsets is None else offsets
        offsets = self._profiles(offsets, len(tasks))
        if offsets.shape[2] != channels:
            raise ValueError(f"offsets have {offsets.shape[2]} channels, the coefficients {channels}")
        kernel.profile_objectives(self.chain, self.loop, tasks, states, offsets,
                                  np.ascontiguousarray(basis, dtype=float), coefficients, np.asarray(weights, dtype=float),
                                  f, g)
        return f, (g if gradient else None), states

    def _profiles(self, profiles: np.ndarray, rows: int) -> np.ndarray:
        """Profiles as the kernel reads them, [rows × n_steps × C]: one channel given as [n_steps] or [rows ×
        n_steps], several as [n_steps × C] or [rows × n_steps × C] (C at most the twin's :attr:`channels`)."""
        profiles = np.asarray(profiles, dtype=float)
        if profiles.ndim == 1 or (profiles.ndim == 2 and profiles.shape[-1] == self.n_steps):
            profiles = profiles[..., None]  # null speeds alone
        shape = (rows, self.n_steps, profiles.shape[-1])
        if profiles.shape[-1] > self.channels:
            raise ValueError(f"profiles have {profiles.shape[-1]} channels; this twin's action has {self.channels}")
        return np.ascontiguousarray(np.broadcast_to(profiles, shape), dtype=float)
