"""``SpaceManipulator-v0``: torque-efficient hand motion of a free-floating space manipulator."""

from __future__ import annotations

import math
import os
from typing import Any

import mujoco
import numpy as np
from gymnasium import spaces, utils
from gymnasium.envs.mujoco import MujocoEnv

from envs import dme
from envs.controller import ComputedTorqueController
from envs.dynamics import N_ARM, FreeFloatingDynamics, FreeFloatingTerms, momentum
from envs.tasks import MinimumJerkProfile, Task, line_is_reachable, reference_task, sample_random_task

DEFAULT_XML = os.path.join(os.path.dirname(__file__), "assets", "space_manipulator.xml")
OBS_SIZE = 31
OBS_BOUND = 100.0  # observations are clipped to ±OBS_BOUND (only reached far past divergence)
TASKS = ("reference", "random")


class SpaceManipulatorEnv(MujocoEnv, utils.EzPickle):
    r"""
    ## Description
    A 2000 kg spacecraft carries a planar 3-link arm (paper §4) in zero gravity with no
    external force, so linear and angular momentum stay zero and the base drifts and
    turns as the arm moves. The hand must follow a straight-line minimum-jerk profile
    from its initial position to a target fixed in the inertial frame in ``duration``
    seconds. Three joints for a 2-D hand task leave one redundant degree of freedom; the
    agent chooses how to use it, and pays for the joint torque that MuJoCo applies.

    The controller inside the environment is the paper's (§3, eqs. 22–29):

    * desired hand velocity ``v_d = ṗ_ref + K_e (p_ref − p)``;
    * commanded joint velocity ``q̇_d = J*⁺ v_d + (I − J*⁺J*) ν`` (eq. 22), where ``ν`` is
      the agent's null-space joint velocity;
    * computed torque ``τ = H* u + c*``, ``u = q̈_d + K_v (q̇_d − q̇) + K_p (q_d − q)``
      (eqs. 24–29).

    ## Action Space
    ``Box(-1, 1, (3,), float32)``: ``ν = nu_max · action`` [rad/s], the null-space joint
    velocity. Actions outside [−1, 1] are **clipped** (``info["action_clipped"]``); NaN or
    inf raise ``ValueError``. The zero action is the paper's conventional norm
    (pseudo-inverse) minimization. Only the component of ν along the null vector of J*
    moves the arm; the projector removes the rest.

    | Num | Action                                  | Min | Max | Unit (after scaling) |
    |-----|-----------------------------------------|-----|-----|----------------------|
    | 0   | null-space velocity request for joint 1 | -1  | 1   | rad/s × nu_max       |
    | 1   | null-space velocity request for joint 2 | -1  | 1   | rad/s × nu_max       |
    | 2   | null-space velocity request for joint 3 | -1  | 1   | rad/s × nu_max       |

    Within one agent step, ν ramps linearly from the previous action to the new one at
    every control tick, so a changed action never becomes a torque spike. ``q̇_d`` is
    piecewise linear between ticks: ``q̈_d = (w − q̇_d)/Δt_c`` reaches the new target
    ``w = J*⁺v_d + Nν`` at the end of the tick, and ``q_d`` is its exact integral.

    ## Observation Space
    ``Box(-100, 100, (31,), float32)`` (values clipped to the box), inertial frame:

    | Num   | Observation                                              | Unit / scaling       |
    |-------|----------------------------------------------------------|----------------------|
    | 0–1   | cos q0, sin q0 (base attitude)                           | unitless             |
    | 2–4   | cos q1, cos q2, cos q3                                   | unitless             |
    | 5–7   | sin q1, sin q2, sin q3                                   | unitless             |
    | 8–10  | q̇1, q̇2, q̇3                                             | rad/s                |
    | 11    | phase t / T                                              | unitless, [0, 1]     |
    | 12–13 | hand error p_ref − p                                     | m / 0.05             |
    | 14–15 | reference velocity ṗ_ref                                 | m/s × 4              |
    | 16–17 | remaining displacement target − p                        | m / 2                |
    | 18–19 | direction of hand motion (unit, the task's line)         | unitless             |
    | 20–21 | sin 2δ, cos 2δ, δ = signed DME axis deviation            | unitless             |
    | 22    | log(λ_max / λ_min) of G (DME anisotropy)                 | unitless / 5         |
    | 23–25 | unit null vector n of J* (n ∝ row₁ × row₂)               | unitless             |
    | 26    | null-space speed nᵀq̇                                    | rad/s                |
    | 27    | ∂α/∂s: axis turn per unit null motion, base included     | rad/rad              |
    | 28–30 | previous action                                          | unitless, [−1, 1]    |

    ## Rewards
    ``reward = reward_torque + reward_tracking + reward_failure`` (all in ``info``):

    * ``reward_torque = −torque_weight · ∫Σ|τᵢ|dt`` over the step (default weight 1.0
      per N·m·s);
    * ``reward_tracking = −tracking_weight · (e / 0.05 m)²`` with e the hand error at the
      end of the step (default weight 0.1);
    * ``reward_failure = −failure_penalty`` once, when the episode ends unsuccessfully or
      diverges (default 20).

    ## Torque metric
    ``info["torque_integral"]`` is ∫Σ|τᵢ|dt [N·m·s] over the step, of the torque MuJoCo
    applied (``data.actuator_force``), summed per control tick: τ is constant over a tick,
    so the sum is the exact integral. At the episode's end
    ``info["episode_torque"]`` is the paper's accumulated total torque and
    ``info["episode_torque_l2"]`` = ∫‖τ‖₂dt. Torque counts only on successful episodes.

    ## Starting State and Tasks
    The base is at rest at the origin with attitude 0. ``task="reference"`` is the
    paper's: q(0) = (15°, −45°, −20°), hand moving by (−1.2, +0.7) m. ``task="random"``
    draws bent arms and 0.5–2.0 m lines that stay reachable (see ``envs.tasks``) from
    ``self.np_random``. ``reset(options={"q0": [3], "target": [2]})`` (or
    ``"displacement"`` [2]) overrides either; unreachable targets raise ``ValueError``.

    ## Episode End
    * Truncation at t = T (``duration``).
    * Termination with ``info["diverged"] = True`` if the state becomes non-finite or the
      hand error exceeds ``divergence_error`` (default 0.5 m).
    * ``info["success"]`` at the end: final hand error < 1 cm and the tracking error
      never above 5 cm.

    ## Time steps
    The computed-torque inner loop (``envs.controller``) runs every ``control_dt`` (5 ms)
    and holds τ between ticks; MuJoCo integrates each tick with RK4 at the MJCF's time
    step (5 ms: one RK4 step per tick; ``control_dt`` must be a multiple of it). The agent
    acts every ``agent_dt`` (0.1 s, 100 actions per 10 s episode).

    ## State for policies
    Analytic policies read the state through public accessors only: ``task``, ``t`` [s],
    ``step_count`` (agent steps taken this episode), ``terms()`` (J*, H*, c*, F),
    ``null_vector()``, ``desired_hand_velocity()``, ``axis_sensitivity()``,
    ``motion_direction()``, ``hand_position()``, ``hand_error()`` and ``momentum()``.
    Whoever writes ``data.qpos``/``qvel`` directly uses ``set_state(qpos, qvel)``, or calls
    ``invalidate_caches()`` after its own ``mj_forward``.

    ## Arguments
    | Parameter          | Default     | Description                                          |
    |--------------------|-------------|------------------------------------------------------|
    | `task`             | "reference" | "reference" or "random"                              |
    | `duration`         | 10.0        | T [s], motion time                                   |
    | `agent_dt`         | 0.1         | agent step [s]                                       |
    | `control_dt`       | 0.005       | computed-torque tick [s]                             |
    | `nu_max`           | 1.0         | null-space velocity per unit action [rad/s]          |
    | `k_e`              | 5.0         | Cartesian feedback gain K_e [1/s]                    |
    | `k_p`, `k_v`       | 100, 20     | joint PD gains K_p [1/s²], K_v [1/s]                 |
    | `reach_margin`     | 0.5         | task reachability margin [m]                         |
    | `divergence_error` | 0.5         | hand error that ends the episode [m]                 |
    | `torque_weight`, `tracking_weight`, `failure_penalty` | 1.0, 0.1, 20 | reward weights |
    | `xml_file`         | bundled     | path to an alternative MJCF of the same structure    |

    ## Version History
    * v0: initial version (MJCF step 5 ms since the controller moved to ``envs.controller``;
      it was 1 ms, and episode torques agree to 4e-9, ``python -m studies.timestep_check``).
    """

    metadata = {"render_modes": ["human", "rgb_array", "depth_array", "rgbd_tuple"]}

    def __init__(
        self,
        task: str = "reference",
        duration: float = 10.0,
        agent_dt: float = 0.1,
        control_dt: float = 0.005,
        nu_max: float = 1.0,
        k_e: float = 5.0,
        k_p: float = 100.0,
        k_v: float = 20.0,
        reach_margin: float = 0.5,
        divergence_error: float = 0.5,
        success_final_error: float = 0.01,
        success_max_error: float = 0.05,
        torque_weight: float = 1.0,
        tracking_weight: float = 0.1,
        failure_penalty: float = 20.0,
        xml_file: str = DEFAULT_XML,
        render_mode: str | None = None,
        width: int = 480,
        height: int = 480,
        **kwargs: Any,
    ) -> None:
        utils.EzPickle.__init__(
            self, task=task, duration=duration, agent_dt=agent_dt, control_dt=control_dt, nu_max=nu_max, k_e=k_e,
            k_p=k_p, k_v=k_v, reach_margin=reach_margin, divergence_error=divergence_error,
            success_final_error=success_final_error, success_max_error=success_max_error, torque_weight=torque_weight,
            tracking_weight=tracking_weight, failure_penalty=failure_penalty, xml_file=xml_file,
            render_mode=render_mode, width=width, height=height, **kwargs)
        if task not in TASKS:
            raise ValueError(f"unknown task {task!r}; expected one of {TASKS}")
        positive = dict(duration=duration, agent_dt=agent_dt, control_dt=control_dt, nu_max=nu_max, k_e=k_e,
                        k_p=k_p, k_v=k_v, divergence_error=divergence_error,
                        success_final_error=success_final_error, success_max_error=success_max_error)
        for name, value in positive.items():
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        for name, value in dict(reach_margin=reach_margin, torque_weight=torque_weight,
                                tracking_weight=tracking_weight, failure_penalty=failure_penalty).items():
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a non-negative finite number, got {value!r}")
        if duration < agent_dt:
            raise ValueError(f"duration ({duration} s) is shorter than one agent step ({agent_dt} s)")
        xml_path = os.path.abspath(os.path.expanduser(str(xml_file)))
        if not os.path.isfile(xml_path):
            raise FileNotFoundError(f"MJCF file not found: {xml_file!r}")
        try:
            probe = mujoco.MjModel.from_xml_path(xml_path)
        except ValueError as err:
            raise ValueError(f"could not compile MJCF {xml_file!r}: {err}") from err
        n_sub = _ratio("control_dt", control_dt, "the MJCF time step", probe.opt.timestep)
        n_ticks = _ratio("agent_dt", agent_dt, "control_dt", control_dt)
        self.n_steps = _ratio("duration", duration, "agent_dt", agent_dt)
        self.dynamics = FreeFloatingDynamics(probe)  # validates the structure; rebound below

        self.metadata = {**type(self).metadata, "render_fps": int(round(1.0 / agent_dt))}
        obs_space = spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(OBS_SIZE,), dtype=np.float32)
        MujocoEnv.__init__(self, xml_path, n_sub * n_ticks, observation_space=obs_space, render_mode=render_mode,
                           width=width, height=height, camera_name="top", **kwargs)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(N_ARM,), dtype=np.float32)
        self.dynamics = FreeFloatingDynamics(self.model)
        self.params = self.dynamics.params

        self.task_name = task
        self.duration = float(duration)
        self.agent_dt = float(agent_dt)
        self.control_dt = float(control_dt)
        self.n_substeps = n_sub
        self.n_ticks = n_ticks
        self.nu_max = float(nu_max)
        self.k_e, self.k_p, self.k_v = float(k_e), float(k_p), float(k_v)
        self.reach_margin = float(reach_margin)
        self.divergence_error = float(divergence_error)
        self.success_final_error = float(success_final_error)
        self.success_max_error = float(success_max_error)
        self.torque_weight = float(torque_weight)
        self.tracking_weight = float(tracking_weight)
        self.failure_penalty = float(failure_penalty)

        link1 = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "link1")
        self._mount = self.model.body_pos[link1, :2].copy()
        self.task: Task | None = None
        self._direction_task: Task | None = None
        self._direction_xy = (1.0, 0.0)
        self._terms: FreeFloatingTerms | None = None
        self._sensitivity: dict[float, dme.AxisSensitivity] = {}
        self.controller = ComputedTorqueController(self.data, self.dynamics, self.k_e, self.k_p, self.k_v,
                                                   self.control_dt)
        self._reset_episode_state()

    # ----------------------------------------------------------------------- reset
    def _reset_episode_state(self) -> None:
        self.t = 0.0
        self._step_count = 0
        self.nu_prev = np.zeros(N_ARM)
        self.prev_action = np.zeros(N_ARM)
        self.episode_torque = 0.0
        self.episode_torque_l2 = 0.0
        self.max_hand_error = 0.0
        self.dme_deviation_sum = 0.0
        self.last_tau = np.zeros(N_ARM)
        self.done = False

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super(MujocoEnv, self).reset(seed=seed)  # gym.Env.reset seeds self.np_random
        options = dict(options or {})
        unknown = set(options) - {"q0", "target", "displacement"}
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; expected 'q0', 'target' or 'displacement'")
        if "target" in options and "displacement" in options:
            raise ValueError("pass either 'target' or 'displacement', not both")
        lengths = self.params.link_lengths
        if self.task_name == "reference":
            base_task = reference_task(self._mount, lengths)
        else:
            base_task = sample_random_task(self.np_random, self._mount, lengths, self.reach_margin)
        q0 = base_task.q0 if "q0" not in options else _vector(options["q0"], 3, "q0")

        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[3:] = q0
        mujoco.mj_forward(self.model, self.data)
        start = self.hand_position()
        if "target" in options:
            target = _vector(options["target"], 2, "target")
        elif "displacement" in options:
            target = start + _vector(options["displacement"], 2, "displacement")
        else:
            target = start + base_task.displacement
        if np.linalg.norm(target - start) < 1e-6:
            raise ValueError("target coincides with the initial hand position")
        shoulder = self.data.xanchor[3, :2]
        if not line_is_reachable(shoulder, start, target, self.params.arm_reach, self.reach_margin):
            raise ValueError(
                f"unreachable target {target.tolist()}: the line from {start.round(3).tolist()} leaves the annulus "
                f"{self.reach_margin:.2f}–{self.params.arm_reach - self.reach_margin:.2f} m around joint 1"
            )
        self.task = Task(q0=np.array(q0, dtype=float), start=start, target=target)
        self.profile = MinimumJerkProfile(start, target, self.duration)
        self._reset_episode_state()
        self.controller.reset()
        self.base_attitude0 = float(self.data.qpos[2])
        self.invalidate_caches()
        obs = self._get_obs()
        info = self._get_reset_info()
        if self.render_mode == "human":
            self.render()
        return obs, info

    @property
    def constructor_kwargs(self) -> dict[str, Any]:
        """The keyword arguments this env was built with (to build an identical copy)."""
        return dict(self._ezpickle_kwargs)

    def reset_model(self) -> np.ndarray:  # MujocoEnv API; reset() does the work
        return self._get_obs()

    def _get_reset_info(self) -> dict[str, Any]:
        return {"task_start": self.task.start.copy(), "task_target": self.task.target.copy(),
                "q0": self.task.q0.copy()}

    # ------------------------------------------------------------------ state access
    def hand_position(self) -> np.ndarray:
        """Hand position [2, m], inertial frame."""
        return self.data.site_xpos[self.dynamics.hand_site, :2].copy()

    def terms(self) -> FreeFloatingTerms:
        """Free-floating quantities at the current state (cached until the next step)."""
        if self._terms is None:
            self._terms = self.dynamics.compute(self.data)
        return self._terms

    def invalidate_caches(self) -> None:
        """Forget what was cached for the current state (``terms()``, ``axis_sensitivity()``).

        ``step`` and ``reset`` do it; call it after moving ``data`` by hand and ``mj_forward``.
        """
        self._terms = None
        self._sensitivity = {}

    def set_state(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Put the simulation at ``qpos`` [6], ``qvel`` [6] (``mj_forward`` included) and drop the caches.

        The episode's bookkeeping (time, desired trajectory, torque) is left as it is.
        """
        super().set_state(np.asarray(qpos, dtype=float), np.asarray(qvel, dtype=float))
        self.invalidate_caches()

    @property
    def step_count(self) -> int:
        """Agent steps taken in the current episode (0 after ``reset``)."""
        return self._step_count

    def desired_hand_velocity(self) -> np.ndarray:
        """v_d = ṗ_ref + K_e (p_ref − p) [2, m/s] at the current time."""
        p_ref, v_ref = self.profile(self.t)
        return v_ref + self.k_e * (p_ref - self.data.site_xpos[self.dynamics.hand_site, :2])

    def hand_error(self) -> float:
        """‖p_ref(t) − p‖ [m]."""
        rx, ry, _, _ = self.profile.at(self.t)
        hx, hy, _ = self.data.site_xpos[self.dynamics.hand_site].tolist()
        return math.hypot(rx - hx, ry - hy)

    def axis_sensitivity(self, gap_damping: float = 1e-3) -> dme.AxisSensitivity:
        """DME major axis and its sensitivity at the current state (eqs. 7–19), cached per state."""
        cached = self._sensitivity.get(gap_damping)
        if cached is None:
            terms = self.terms()
            J_pinv, gram_inv = terms.pinv()
            G = dme.dme_matrix(terms.J_star, terms.H_star, J_pinv)  # eq. 7
            dH, dJ = self.dynamics.reduced_derivatives(terms, self.data)
            dG = np.empty((4, 2, 2))  # k = (q0, q1, q2, q3)
            dG[0] = dme.attitude_derivative(G)
            dG[1:] = dme.dme_derivatives(terms.J_star, terms.H_star, dJ, dH, J_pinv, gram_inv)
            cached = self._sensitivity[gap_damping] = dme.eigenvector_sensitivity(G, dG, terms.F, gap_damping)
        return cached

    def null_vector(self) -> np.ndarray:
        """Unit null vector n [3] of J*, oriented as row₁ × row₂ (continuous in q)."""
        (a0, a1, a2), (b0, b1, b2) = self.terms().J_star.tolist()
        n0, n1, n2 = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0  # row₁ × row₂
        norm = max(math.sqrt(n0 * n0 + n1 * n1 + n2 * n2), 1e-12)
        return np.array([n0 / norm, n1 / norm, n2 / norm])

    # ------------------------------------------------------------------------ step
    def step(self, action: np.ndarray):
        nu_new, clipped, action_clipped = self._checked_action(action)
        torque_step, torque_l2_step, max_error_step, diverged = self._run_ticks(nu_new)
        self.invalidate_caches()
        self.last_tau = self.data.actuator_force.copy()
        self.nu_prev = nu_new
        self.prev_action = clipped
        self._step_count += 1
        self.t = self._step_count * self.agent_dt  # on the agent grid, free of the ticks' rounding drift
        self.episode_torque += torque_step
        self.episode_torque_l2 += torque_l2_step
        self.max_hand_error = max(self.max_hand_error, max_error_step)

        truncated = (not diverged) and self._step_count >= self.n_steps
        terminated = diverged
        if diverged:
            obs = np.zeros(OBS_SIZE, dtype=np.float32)
            hand_error = float("nan")
            deviation = float("nan")
        else:
            obs = self._get_obs()
            hand_error = self.hand_error()
            deviation = self._last_deviation
            self.dme_deviation_sum += deviation
        success = bool(truncated and hand_error < self.success_final_error
                       and self.max_hand_error <= self.success_max_error)
        reward, reward_info = self._get_rew(torque_step, hand_error, diverged, terminated or truncated, success)
        info: dict[str, Any] = {
            "torque_integral": torque_step,
            "torque_l2_integral": torque_l2_step,
            "tau": self.last_tau.copy(),
            "hand_error": hand_error,
            "max_hand_error_step": max_error_step,
            "dme_deviation": deviation,
            "nu": nu_new.copy(),
            "action_clipped": action_clipped,
            "diverged": diverged,
            "t": self.t,
            **reward_info,
        }
        if terminated or truncated:
            self.done = True
            info.update(self._episode_summary(success, hand_error))
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    def _checked_action(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """(ν [3, rad/s], the clipped action [3], whether it was clipped); raises on bad input."""
        if self.task is None:
            raise RuntimeError("call reset() before step()")
        if self.done:
            raise RuntimeError("episode has ended; call reset()")
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != (N_ARM,):
            raise ValueError(f"action must have shape (3,), got {np.shape(action)}")
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action contains NaN or inf: {action.tolist()}")
        clipped = np.clip(action, -1.0, 1.0)
        return self.nu_max * clipped, clipped, bool(np.any(clipped != action))

    def _run_ticks(self, nu_new: np.ndarray) -> tuple[float, float, float, bool]:
        """One agent step of control ticks, ν ramping from the previous action's to ``nu_new``.

        Returns:
            ∫Σ|τᵢ|dt [N·m·s], ∫‖τ‖dt [N·m·s], the largest hand error [m] and whether the
            simulation diverged (then the loop stopped at that tick).
        """
        model, data = self.model, self.data
        torque_step = torque_l2_step = max_error_step = 0.0
        dt_c, n_ticks, n_substeps = self.control_dt, self.n_ticks, self.n_substeps
        tick_control, reference = self.controller.tick, self.profile.at
        mj_step, mj_forward = mujoco.mj_step, mujoco.mj_forward
        hand, force, qpos, qvel = data.site_xpos[self.dynamics.hand_site], data.actuator_force, data.qpos, data.qvel
        nu0, nu1, nu2 = self.nu_prev.tolist()
        dnu0, dnu1, dnu2 = (nu_new - self.nu_prev).tolist()
        t, limit = self.t, self.divergence_error
        ref = reference(t)
        # MuJoCo answers a NaN/inf/huge qpos, qvel or qacc with a warning and a reset of the
        # simulation to qpos0, which leaves a finite but meaningless state: count its warnings.
        warnings = data.warning.number
        n_warnings = sum(warnings.tolist())
        for tick in range(1, n_ticks + 1):
            frac = tick / n_ticks
            tick_control((nu0 + dnu0 * frac, nu1 + dnu1 * frac, nu2 + dnu2 * frac), ref)  # ν ramps to the action
            mj_step(model, data, nstep=n_substeps)
            a0, a1, a2 = force.tolist()  # constant over the tick (motor, no activation)
            torque_step += (abs(a0) + abs(a1) + abs(a2)) * dt_c
            torque_l2_step += math.sqrt(a0 * a0 + a1 * a1 + a2 * a2) * dt_c
            t += dt_c
            mj_forward(model, data)
            # one sum per vector is finite iff every entry is, barring overflow; the exact test settles that
            if not (math.isfinite(sum(qpos.tolist()) + sum(qvel.tolist()))
                    or (np.isfinite(qpos).all() and np.isfinite(qvel).all())):
                return torque_step, torque_l2_step, max_error_step, True
            if sum(warnings.tolist()) != n_warnings:  # MuJoCo reset an unstable simulation
                return torque_step, torque_l2_step, max_error_step, True
            ref = reference(t)
            hx, hy, _ = hand.tolist()
            err = math.hypot(ref[0] - hx, ref[1] - hy)  # hand_error()
            if err > max_error_step:
                max_error_step = err
            if err > limit:
                return torque_step, torque_l2_step, max_error_step, True
        return torque_step, torque_l2_step, max_error_step, False

    def _episode_summary(self, success: bool, final_error: float) -> dict[str, Any]:
        return {
            "episode_torque": self.episode_torque,
            "episode_torque_l2": self.episode_torque_l2,
            "success": success,
            "final_hand_error": final_error,
            "max_hand_error": self.max_hand_error,
            "base_attitude_change": float(self.data.qpos[2] - self.base_attitude0),
            "mean_dme_deviation": self.dme_deviation_sum / max(self.step_count, 1),
        }

    def _get_rew(self, torque_step: float, hand_error: float, diverged: bool, ended: bool,
                 success: bool) -> tuple[float, dict[str, float]]:
        reward_torque = -self.torque_weight * torque_step
        error = self.divergence_error if diverged else hand_error
        reward_tracking = -self.tracking_weight * (error / 0.05) ** 2
        reward_failure = -self.failure_penalty if (ended and not success) else 0.0
        reward = reward_torque + reward_tracking + reward_failure
        return reward, {"reward_torque": reward_torque, "reward_tracking": reward_tracking,
                        "reward_failure": reward_failure}

    # ----------------------------------------------------------------- observation
    def _get_obs(self) -> np.ndarray:
        data = self.data
        q0, q1, q2, q3 = data.qpos[2:].tolist()
        w1, w2, w3 = data.qvel[3:].tolist()
        px, py = data.site_xpos[self.dynamics.hand_site, :2].tolist()
        rx, ry, vx, vy = self.profile.at(self.t)
        tx, ty = self.task.target.tolist()
        sens = self.axis_sensitivity()
        dx, dy = direction = self.motion_direction()
        delta = dme.signed_axis_deviation(sens.axis.alpha, direction)
        self._last_deviation = abs(delta)
        n = self.null_vector()
        n1, n2, n3 = n.tolist()
        lam_ratio = max(sens.axis.lam_max, 1e-300) / max(sens.axis.lam_min, 1e-300)
        obs = np.array([
            math.cos(q0), math.sin(q0),
            math.cos(q1), math.cos(q2), math.cos(q3), math.sin(q1), math.sin(q2), math.sin(q3),
            w1, w2, w3,
            self.t / self.duration,
            (rx - px) / 0.05, (ry - py) / 0.05,
            vx * 4.0, vy * 4.0,
            (tx - px) / 2.0, (ty - py) / 2.0,
            dx, dy,
            math.sin(2 * delta), math.cos(2 * delta),
            math.log(lam_ratio) / 5.0,
            n1, n2, n3,
            n1 * w1 + n2 * w2 + n3 * w3,
            float(sens.dalpha_dq @ n),
            *self.prev_action.tolist(),
        ])
        return np.clip(obs, -OBS_BOUND, OBS_BOUND, out=obs).astype(np.float32)

    def motion_direction(self) -> tuple[float, float]:
        """The task's unit direction of hand motion (x, y) [unitless], cached per task.

        Equal to ``self.task.direction`` without recomputing it at every call.
        """
        if self._direction_task is not self.task:
            self._direction_task, self._direction_xy = self.task, tuple(self.task.direction.tolist())
        return self._direction_xy

    # --------------------------------------------------------------------- render
    def render(self):
        if self.task is not None:
            renderer = self.mujoco_renderer
            p_ref, _ = self.profile(self.t)
            renderer._get_viewer(self.render_mode)  # markers live on the active viewer
            viewer = renderer.viewer
            viewer.add_marker(pos=np.r_[self.task.target, 0.4], size=np.full(3, 0.22),
                              rgba=np.array([0.1, 1.0, 0.2, 0.9]), type=mujoco.mjtGeom.mjGEOM_SPHERE, label="")
            viewer.add_marker(pos=np.r_[p_ref, 0.45], size=np.full(3, 0.12),
                              rgba=np.array([1.0, 1.0, 1.0, 0.9]), type=mujoco.mjtGeom.mjGEOM_SPHERE, label="")
            for s in np.linspace(0.0, 1.0, 15):
                point = self.task.start + s * self.task.displacement
                viewer.add_marker(pos=np.r_[point, 0.35], size=np.full(3, 0.05),
                                  rgba=np.array([0.1, 1.0, 0.2, 0.6]), type=mujoco.mjtGeom.mjGEOM_SPHERE, label="")
        return super().render()

    def momentum(self) -> tuple[np.ndarray, float, float]:
        """(P [2], L, gross scale) of the system; see :func:`envs.dynamics.momentum`."""
        return momentum(self.model, self.data, self.params)


def _ratio(name: str, value: float, base_name: str, base: float) -> int:
    n = value / base
    k = int(round(n))
    if k < 1 or abs(n - k) > 1e-6 * max(1.0, n):
        raise ValueError(f"{name} ({value}) must be a positive integer multiple of {base_name} ({base})")
    return k


def _vector(value: Any, size: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (size,):
        raise ValueError(f"{name} must have {size} elements, got shape {np.shape(value)}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr
