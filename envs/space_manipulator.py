"""``SpaceManipulator-v0``: torque-efficient hand motion of a free-floating space manipulator."""

from __future__ import annotations

import math
import os
from typing import Any

import mujoco
import numpy as np
from gymnasium import spaces, utils
from gymnasium.envs.mujoco import MujocoEnv

from envs import dme, kernel, rules
from envs.controller import ComputedTorqueController
from envs.dynamics import (
    N_ARM,
    FreeFloatingTerms,
    Plant,
    PlantError,
    chain_constants,
    momentum,
    robot_parameters,
)
from envs.estimator import PayloadEstimator
from envs.settings import PATH_AXES, EnvSettings, action_size, torque_limits
from envs.tasks import MinimumJerkProfile, Task, draw_task, line_is_reachable

OBS_SIZE = rules.OBS_SIZE
OBS_BOUND = rules.OBS_BOUND
#: ``MujocoEnv``'s keyword arguments that the env passes on (rendering); any other name must be a setting.
RENDER_KWARGS = ("camera_id", "default_camera_config", "max_geom", "visual_options")
#: ``reset`` options: the task's, then the episode's plant (``envs.dynamics.PlantError``).
RESET_OPTIONS = ("q0", "target", "displacement", "payload_mass", "mass_ratios", "inertia_ratios")
#: Mixed with a reset seed into the seed of the plant's draws and the sensor noise (apart from the task's).
MODEL_ERROR_STREAM = 0x9A710AD


def _observation_table() -> str:
    rows = ["| Num   | Observation | Unit / scaling |", "|-------|-------------|----------------|"]
    rows += [f"| {num} | {what} | {unit} |" for num, what, unit in rules.OBSERVATION]
    return "\n    ".join(rows)


def compile_plant(xml_file: str) -> mujoco.MjModel:
    """The MJCF ``xml_file`` compiled, with a one-line error for a missing or broken file."""
    path = os.path.abspath(os.path.expanduser(str(xml_file)))
    if not os.path.isfile(path):
        raise FileNotFoundError(f"MJCF file not found: {xml_file!r}")
    try:
        return mujoco.MjModel.from_xml_path(path)
    except ValueError as err:
        raise ValueError(f"could not compile MJCF {xml_file!r}: {err}") from err


class SpaceManipulatorEnv(MujocoEnv, utils.EzPickle):
    r"""
    ## Description
    A 2000 kg spacecraft carries a planar 3-link arm (paper §4) in zero gravity with no
    external force, so linear and angular momentum stay zero and the base drifts and
    turns as the arm moves. The hand must follow a straight-line minimum-jerk profile
    from its initial position to a target fixed in the inertial frame in ``duration``
    seconds. Three joints for a 2-D hand task leave one redundant degree of freedom; the
    agent chooses how to use it, and pays for the joint torque that MuJoCo applies.

    The controller inside the environment is the paper's (§3, eqs. 22–29), computed by the
    compiled kernel (``envs.kernel``) from MuJoCo's state at every control tick:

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

    ``action_mode="torque"`` (opt-in, as Reacher's action) makes the action the joint torque,
    ``τ = scale · action`` [N·m], held over the agent step's ticks with no controller: MuJoCo
    integrates it open loop, and the hand's reference, the success rules, the torque metric and
    the observation are the same as the default mode's (``info["nu"]`` is zero). The scale is
    ``torque_limit`` where one is set (action ±1 is the limit), else ``torque_scale`` (1000 N·m,
    above the physical limit's peaks, ``policies.limit``). The ``limit`` policy replays the
    optimal-control limit's torques through this mode.

    | Num | Action (``torque`` mode)  | Min | Max | Unit (after scaling) |
    |-----|---------------------------|-----|-----|----------------------|
    | 0   | torque of joint 1         | -1  | 1   | N·m × scale          |
    | 1   | torque of joint 2         | -1  | 1   | N·m × scale          |
    | 2   | torque of joint 3         | -1  | 1   | N·m × scale          |

    ``action_mode="path"`` (opt-in) keeps the null-space velocity and adds a path action: the rate of a
    bounded correction δ of the hand's reference, along and across the line (``envs.kernel.path``). A
    state z integrates ``path_rate`` × the path action (ramped within the agent step as ν is), and
    δ = R(t)·(z_a u + z_c n)/√(1 + |z|²), u the line's direction, n across it, so |δ| < R(t) for every
    action: R(t) is ``path_margin`` (4.5 cm) and shrinks to ``path_final`` (0.5 cm) over the last
    ``path_settle`` (1 s). The controller tracks p_ref + δ with ṗ_ref + δ̇; the success rules, the reward
    and the torque metric measure the hand against p_ref. ``"path_along"`` has the along-line component
    alone. A zero path action is the default mode bit for bit, and a policy that returns ν/ν_max [3] acts
    so (``policies.base.Policy.predict``). ``info["path_offset"]`` is δ [2, m] at the step's end.

    | Num | Action (``path`` mode; ``path_along``: 0–3)              | Min | Max | Unit (after scaling) |
    |-----|----------------------------------------------------------|-----|-----|----------------------|
    | 0–2 | null-space velocity request for joints 1–3               | -1  | 1   | rad/s × nu_max       |
    | 3   | rate of the correction's state along the line, ż_a       | -1  | 1   | 1/s × path_rate      |
    | 4   | rate of the correction's state across the line, ż_c      | -1  | 1   | 1/s × path_rate      |

    ## Observation Space
    ``Box(-100, 100, (31,), float32)`` (values clipped to the box), inertial frame
    (``envs.rules.write_observation``; zeros after a divergence):

    {observation_table}

    In the ``path`` modes ``(35,)``: 31–32 are z/√(1 + |z|²) = δ/R(t) along and across the line and
    33–34 the previous path action (``envs.kernel.path.write_path_observation``).

    ## Rewards
    ``reward = reward_torque + reward_tracking + reward_failure`` (all in ``info``;
    ``envs.rules.reward_terms``):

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
    ``info["peak_torque"]`` is the step's largest |τᵢ| over its ticks [N·m] and ``info["saturated_ticks"]``
    how many of its ticks had a joint at ``torque_limit``; the episode's end adds ``episode_peak_torque``
    [N·m] and ``saturated_fraction`` (of the episode's ticks), all of MuJoCo's ``actuator_force``.

    ## Starting State and Tasks
    The base is at rest at the origin with attitude 0. ``task="reference"`` is the
    paper's: q(0) = (15°, −45°, −20°), hand moving by (−1.2, +0.7) m. ``task="random"``
    draws bent arms and 0.5–2.0 m lines that stay reachable (``envs.tasks.draw_task``) from
    ``self.np_random``. ``reset(options={"q0": [3], "target": [2]})`` (or
    ``"displacement"`` [2]) overrides either; unreachable targets raise ``ValueError``.

    ## Model error and payloads
    The plant MuJoCo integrates and the controller's model of it are separate objects:
    the MJCF's robot (``params``, ``nominal_chain``), the episode's plant (``plant``, its
    constants ``plant_chain``) and the controller's chain (``controller_model``).

    * ``payload_mass`` [kg]: a point mass at the hand, the MJCF's ``payload`` body, that
      MuJoCo carries (a captured object).
    * ``mass_ratio_range``, ``inertia_ratio_range``: every robot body's mass and inertia
      times a ratio drawn from U(low, high) at reset (default (1, 1): none).
    * ``controller_model``: ``"exact"``, the chain of the plant (payload and ratios
      included); ``"nominal"``, the MJCF's robot; ``"estimated"``, the MJCF's robot with
      the payload ``envs.estimator`` estimates from the momentum it measures every tick,
      rebuilt after every agent step (0 kg until the hand moves; its standard error
      ``payload_estimate_std``).
    * ``velocity_noise``: relative std of the noise on the velocities the estimator
      measures.

    Per episode, ``reset(options={"payload_mass": kg, "mass_ratios": [4],
    "inertia_ratios": [4]})`` overrides the setting and the draws (base, links 1–3). The
    draws and the sensor noise come from their own generator, seeded by ``reset(seed=s)``,
    so a seed's task is the nominal env's. ``info`` reports ``payload_mass`` (what MuJoCo
    carries) and ``payload_estimate`` (what the controller's model carries: the true mass,
    0 or the estimate) at every step, and the ratios at reset; ``replay_options()`` gives
    the options that repeat the episode's task and plant.

    ## Episode End
    * Truncation at t = T (``duration``).
    * Termination with ``info["diverged"] = True`` if the state becomes non-finite, MuJoCo
      warns (it resets an unstable simulation), or the hand error exceeds
      ``divergence_error`` (default 0.5 m; ``envs.rules.is_diverged``).
    * ``info["success"]`` at the end: final hand error < 1 cm and the tracking error
      never above 5 cm (``envs.rules.is_success``).

    ## Time steps
    The computed-torque inner loop (``envs.controller``) runs every ``control_dt`` (5 ms)
    and holds τ between ticks; MuJoCo integrates each tick with RK4 at the MJCF's time
    step (5 ms: one RK4 step per tick; ``control_dt`` must be a multiple of it). The agent
    acts every ``agent_dt`` (0.1 s, 100 actions per 10 s episode).

    ## State for policies
    Analytic policies read the state through public accessors only: ``task``, ``t`` [s],
    ``step_count`` (agent steps taken this episode), ``terms()`` (J*, H*, c*, F),
    ``null_vector()``, ``desired_hand_velocity()``, ``axis_sensitivity()``,
    ``motion_direction()``, ``hand_position()``, ``hand_error()``, ``momentum()``, and for
    compiled policies ``controller_model`` (the kernel's constants), ``data.qpos`` and
    ``kernel_terms()``. ``plant_chain`` is the plant's truth, for oracles and tests: a controller
    that does not know the plant does not read it. Whoever writes ``data.qpos``/``qvel`` directly uses
    ``set_state(qpos, qvel)``, or calls ``invalidate_caches()`` after its own ``mj_forward``.

    ## Arguments
    ``render_mode``, ``width``, ``height``, ``settings`` (an ``envs.settings.EnvSettings``)
    and any of its fields as keyword arguments, which override ``settings``'s:

    {settings_table}

    ## Version History
    * v0: initial version (MJCF step 5 ms since the controller moved to ``envs.controller``;
      it was 1 ms, and episode torques agree to 4e-9, ``python -m studies.timestep_check``).
      The controller's J*, H*, c* come from the compiled kernel's closed forms (``envs.kernel``;
      equal to MuJoCo's reduction to 1e-13; the pinned torques are unchanged).
      Model error (a payload at the hand, mass and inertia ratios, ``controller_model``,
      ``velocity_noise``) added as settings and reset options; at their defaults the env is the
      same bit for bit (``tests/test_payload.py``).
      ``torque_limit`` [N·m] added (one value or one per joint; default inf, the same bit for bit): the
      controller saturates τᵢ at it and MuJoCo's actuators cannot exceed it (``forcerange``); ``info`` gains
      ``peak_torque`` (the step's largest |τᵢ| of any tick [N·m]) and ``saturated_ticks`` (its ticks with a
      joint at the limit), and the episode's end ``episode_peak_torque`` [N·m] and ``saturated_fraction``
      (of its ticks) (``tests/test_torque_limit.py``).
      ``action_mode="torque"`` added (the joint torque as the action, open loop; default ``"null_speed"``, the
      same bit for bit) with ``torque_scale`` (``tests/test_torque_mode.py``).
      ``action_mode="path"`` and ``"path_along"`` added (the null-space velocity and a bounded correction of the
      hand's reference; default ``"null_speed"``, the same bit for bit) with ``path_margin``, ``path_final``,
      ``path_settle`` and ``path_rate``; ``info["path_offset"]`` in those modes (``tests/test_path_mode.py``).
    """

    metadata = {"render_modes": ["human", "rgb_array", "depth_array", "rgbd_tuple"]}

    def __init__(self, render_mode: str | None = None, width: int = 480, height: int = 480,
                 settings: EnvSettings | None = None, **kwargs: Any) -> None:
        EnvSettings.check_names(kwargs, RENDER_KWARGS)
        changes = {name: kwargs.pop(name) for name in list(kwargs) if name in EnvSettings.names()}
        self.settings = EnvSettings.from_kwargs(changes, settings)
        utils.EzPickle.__init__(self, render_mode=render_mode, width=width, height=height, **self.settings.as_dict(),
                                **kwargs)
        s = self.settings
        probe = compile_plant(s.xml_file)
        self.n_substeps = _ratio("control_dt", s.control_dt, "the MJCF time step", probe.opt.timestep)
        chain_constants(probe)  # the structure the kernel models, checked before MujocoEnv opens anything
        if np.any(probe.actuator_forcelimited):
            raise ValueError(f"the MJCF {s.xml_file!r} limits its actuators' force; a torque limit is the "
                             f"torque_limit setting (the controller saturates at it)")
        self.metadata = {**type(self).metadata, "render_fps": int(round(1.0 / s.agent_dt))}
        #: The ``path`` modes' correction components (0: another mode), ``envs.kernel.path``.
        self.path_axes = PATH_AXES.get(s.action_mode, 0)
        self.obs_size = rules.observation_size(s.action_mode)
        obs_space = spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(self.obs_size,), dtype=np.float32)
        MujocoEnv.__init__(self, os.path.abspath(os.path.expanduser(str(s.xml_file))), self.n_substeps * s.n_ticks,
                           observation_space=obs_space, render_mode=render_mode, width=width, height=height,
                           camera_name="top", **kwargs)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(action_size(s.action_mode),), dtype=np.float32)
        #: Whether the action is the joint torque (``action_mode="torque"``) rather than the null-space velocity.
        self.torque_mode = s.action_mode == "torque"
        if self.torque_mode and s.controller_model == "estimated":
            raise ValueError('action_mode="torque" has no controller, so no payload to estimate: '
                             'controller_model="estimated" needs action_mode="null_speed"')
        #: The MJCF's robot, unloaded: its parameters and its chain (``envs.kernel.chain_model`` constants).
        self.params = robot_parameters(self.model)
        self.nominal_chain = chain_constants(self.model)
        self.nominal_chain.flags.writeable = False
        #: The joints' torque limits [3, N·m] (``torque_limit``; inf: none): MuJoCo's actuators cannot exceed them.
        self.torque_limits = np.array(torque_limits(s.torque_limit))
        limited = np.isfinite(self.torque_limits)
        #: The ``torque`` mode's torque per unit action [3, N·m]: the limit where there is one, else ``torque_scale``.
        self.torque_scales = np.where(limited, self.torque_limits, s.torque_scale)
        self.model.actuator_forcelimited[:] = limited
        self.model.actuator_forcerange[limited] = np.stack([-self.torque_limits, self.torque_limits], 1)[limited]
        #: The plant MuJoCo integrates: the MJCF's robot with the episode's payload and ratios.
        self.plant = Plant(self.model)
        self.plant.apply(PlantError(payload_mass=s.payload_mass), self.data)  # the ratios are drawn at reset
        self._plant_chain = self.plant.chain()
        self._plant_chain.flags.writeable = False
        self._error_rng = np.random.default_rng()  # the plant's draws and the sensor noise; seeded by reset
        self.estimator = (PayloadEstimator(self.nominal_chain, s.velocity_noise)
                          if s.controller_model == "estimated" else None)
        #: The controller's model of the robot (``envs.kernel.chain_model`` constants), updated in place:
        #: the plant's (``controller_model="exact"``), the MJCF's robot, or it with the estimated payload.
        self.controller_model = self._controller_chain().copy()
        self.loop = kernel.loop_vector(s)
        self.n_steps, self.n_ticks = s.n_steps, s.n_ticks
        self.hand_site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, "hand")
        self.base_body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "base")
        link1 = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "link1")
        self._mount = self.model.body_pos[link1, :2].copy()
        self.task: Task | None = None
        self._task = np.zeros(1, dtype=kernel.TASK_DTYPE)
        self._direction_xy = (1.0, 0.0)
        self._T = np.zeros(kernel.T_SIZE)  # the kernel's terms at the current state, with their Jacobian
        self._E = np.zeros(kernel.E_SIZE)  # and the DME sensitivity (at dme.GAP_DAMPING)
        self._terms_valid = False
        self._obs = np.zeros(self.obs_size, dtype=np.float32)
        self._nu, self._clipped = np.zeros(N_ARM), np.zeros(N_ARM)
        self.controller = ComputedTorqueController(self.model, self.data, self.controller_model, self.loop,
                                                   self.n_substeps, estimator=self.estimator)
        self._reset_episode_state()

    # ------------------------------------------------------------------ plant and model
    @property
    def plant_chain(self) -> np.ndarray:
        """The plant's constants [MODEL_SIZE] this episode (payload and ratios included), read-only: the truth."""
        return self._plant_chain

    @property
    def payload_estimate(self) -> float:
        """The payload [kg] the controller's model carries: the plant's (exact), 0 (nominal) or the estimate."""
        if self.estimator is not None:
            return self.estimator.estimate
        return self.plant.error.payload_mass if self.settings.controller_model == "exact" else 0.0

    @property
    def payload_estimate_std(self) -> float:
        """The standard error [kg] of :attr:`payload_estimate` (0 for a model that does not estimate)."""
        return self.estimator.std if self.estimator is not None else 0.0

    def _controller_chain(self) -> np.ndarray:
        """The chain ``controller_model`` should hold now (``controller_model`` setting)."""
        if self.settings.controller_model == "exact":
            return self._plant_chain
        if self.settings.controller_model == "nominal":
            return self.nominal_chain
        p = self.params  # the MJCF's robot with the estimated point mass at the hand
        return kernel.chain_model(p.masses, p.inertias_zz, p.link_lengths, p.com_offsets, p.mount_offset,
                                  self.payload_estimate)

    def _draw_plant(self, options: dict[str, Any]) -> PlantError:
        """The episode's plant: the options' values, else the setting's payload and ratios drawn from
        the model-error generator (drawn either way, so that the stream does not depend on the options)."""
        s, rng = self.settings, self._error_rng
        masses, inertias = rng.uniform(*s.mass_ratio_range, 4), rng.uniform(*s.inertia_ratio_range, 4)
        payload = options.get("payload_mass", s.payload_mass)
        if isinstance(payload, bool) or not isinstance(payload, (int, float, np.floating, np.integer)) or not (
                math.isfinite(payload) and payload >= 0):
            raise ValueError(f"payload_mass must be a non-negative finite number of kg, got {payload!r}")
        ratios = []
        for name, drawn in (("mass_ratios", masses), ("inertia_ratios", inertias)):
            value = _vector(options[name], 4, name) if name in options else drawn
            if not np.all(value > 0):
                raise ValueError(f"{name} must be positive, got {value.tolist()}")
            ratios.append(tuple(float(v) for v in value))
        return PlantError(payload_mass=float(payload), mass_ratios=ratios[0], inertia_ratios=ratios[1])

    def replay_options(self) -> dict[str, Any]:
        """``reset`` options that repeat the current episode's task and plant (not its sensor noise)."""
        return {"q0": self.task.q0.copy(), "target": self.task.target.copy(), **self.plant.error.as_options()}

    # ----------------------------------------------------------------------- reset
    def _reset_episode_state(self) -> None:
        self.t = 0.0
        self._step_count = 0
        self.nu_prev = np.zeros(N_ARM)
        self.prev_action = np.zeros(N_ARM)
        self.prev_path_action = np.zeros(2)
        self.episode_torque = 0.0
        self.episode_torque_l2 = 0.0
        self.episode_peak_torque = 0.0
        self.episode_saturated_ticks = 0
        self.episode_ticks = 0
        self.max_hand_error = 0.0
        self.dme_deviation_sum = 0.0
        self.last_tau = np.zeros(N_ARM)
        self._last_deviation = float("nan")
        self.done = False

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super(MujocoEnv, self).reset(seed=seed)  # gym.Env.reset seeds self.np_random
        options = dict(options or {})
        unknown = set(options) - set(RESET_OPTIONS)
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; expected one of {', '.join(RESET_OPTIONS)}")
        if "target" in options and "displacement" in options:
            raise ValueError("pass either 'target' or 'displacement', not both")
        s = self.settings
        base_task = draw_task(s.task, self.np_random, self._mount, self.params.link_lengths, s.reach_margin)
        q0 = base_task.q0 if "q0" not in options else _vector(options["q0"], 3, "q0")
        if seed is not None:
            self._error_rng = np.random.default_rng([int(seed), MODEL_ERROR_STREAM])
        self.plant.apply(self._draw_plant(options), self.data)
        self._plant_chain = self.plant.chain()
        self._plant_chain.flags.writeable = False
        if self.estimator is not None:
            self.estimator.reset(self._error_rng)
        np.copyto(self.controller_model, self._controller_chain())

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
        if not line_is_reachable(shoulder, start, target, self.params.arm_reach, s.reach_margin):
            raise ValueError(
                f"unreachable target {target.tolist()}: the line from {start.round(3).tolist()} leaves the annulus "
                f"{s.reach_margin:.2f}–{self.params.arm_reach - s.reach_margin:.2f} m around joint 1"
            )
        self.task = Task(q0=np.array(q0, dtype=float), start=start, target=target)
        self._task = np.zeros(1, dtype=kernel.TASK_DTYPE)
        self._task["q_start"], self._task["start"], self._task["delta"] = q0, start, target - start
        self._task["com"] = self.data.subtree_com[self.base_body, :2]
        self._task.flags.writeable = False
        self._direction_xy = tuple(self.task.direction.tolist())
        self.profile = MinimumJerkProfile(start, target, s.duration)
        self._reset_episode_state()
        self.controller.reset(start, target - start)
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
        error = self.plant.error
        return {"task_start": self.task.start.copy(), "task_target": self.task.target.copy(),
                "q0": self.task.q0.copy(), "payload_mass": error.payload_mass,
                "mass_ratios": np.array(error.mass_ratios), "inertia_ratios": np.array(error.inertia_ratios),
                "payload_estimate": self.payload_estimate}

    # ------------------------------------------------------------------ state access
    def hand_position(self) -> np.ndarray:
        """Hand position [2, m], inertial frame (MuJoCo's site)."""
        return self.data.site_xpos[self.hand_site, :2].copy()

    @property
    def kernel_task(self) -> np.ndarray:
        """The current task as an ``envs.kernel.TASK_DTYPE`` array of one (start angles, start, target − start,
        CoM), read-only: what compiled policies pass to the kernel."""
        return self._task

    def task_record(self) -> np.ndarray:
        """A writable copy of :attr:`kernel_task`."""
        return self._task.copy()

    def kernel_terms(self) -> np.ndarray:
        """The kernel's terms at the current state [T_SIZE] (``envs.kernel.terms``, base frame, with their
        Jacobian; c* at MuJoCo's joint rates), cached until the next step. Read-only."""
        if not self._terms_valid:
            qpos, qvel = self.data.qpos, self.data.qvel
            kernel.terms(self.controller_model, qpos[3], qpos[4], qpos[5], qvel[3], qvel[4], qvel[5], self._T, True)
            kernel.dme_sensitivity(self._T, qpos[2], dme.GAP_DAMPING, self._E)
            self._terms_valid = True
        return self._T

    def kernel_dme(self, gap_damping: float = dme.GAP_DAMPING) -> np.ndarray:
        """The DME and its sensitivity at the current state [E_SIZE] (``envs.kernel.dme_sensitivity``),
        cached at the default gap damping. Read-only."""
        T = self.kernel_terms()
        if gap_damping == dme.GAP_DAMPING:
            return self._E
        E = np.zeros(kernel.E_SIZE)
        kernel.dme_sensitivity(T, float(self.data.qpos[2]), gap_damping, E)
        return E

    def terms(self) -> FreeFloatingTerms:
        """J* [2×3] (inertial frame), H* [3×3], c* [3] and F [3] at the current state (the controller's model)."""
        T = self.kernel_terms()
        c0, s0 = math.cos(self.data.qpos[2]), math.sin(self.data.qpos[2])
        J = np.array(kernel.rotated_jacobian(T, c0, s0)).reshape(2, 3)
        h = T[kernel.T_H:kernel.T_H + 6]
        H = np.array([[h[0], h[1], h[2]], [h[1], h[3], h[4]], [h[2], h[4], h[5]]])
        return FreeFloatingTerms(J_star=J, H_star=H, c_star=T[kernel.T_C:kernel.T_C + 3].copy(),
                                 F=T[kernel.T_F:kernel.T_F + 3].copy())

    def invalidate_caches(self) -> None:
        """Forget what was cached for the current state (``terms()``, ``axis_sensitivity()``).

        ``step`` and ``reset`` do it; call it after moving ``data`` by hand and ``mj_forward``.
        """
        self._terms_valid = False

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
        """v_d = ṗ_ref + K_e (p_ref − p) [2, m/s] at the current time (``envs.kernel.env_desired_hand_velocity``)."""
        return np.array(kernel.env_desired_hand_velocity(self.controller_model, self.loop, self._task[0],
                                                         self.data.qpos, self._step_count))

    def hand_error(self) -> float:
        """‖p_ref(t) − p‖ [m]."""
        rx, ry, _, _ = self.profile.at(self.t)
        hx, hy, _ = self.data.site_xpos[self.hand_site].tolist()
        return math.hypot(rx - hx, ry - hy)

    def axis_sensitivity(self, gap_damping: float = dme.GAP_DAMPING) -> dme.AxisSensitivity:
        """DME major axis and its sensitivity at the current state (eqs. 7–19), inertial frame."""
        T, E = self.kernel_terms(), self.kernel_dme(gap_damping)
        q0 = float(self.data.qpos[2])
        R = np.array([[math.cos(q0), -math.sin(q0)], [math.sin(q0), math.cos(q0)]])

        def sym(a: float, b: float, c: float) -> np.ndarray:
            return R @ np.array([[a, b], [b, c]]) @ R.T

        G = sym(*E[kernel.E_G:kernel.E_G + 3])
        dG = np.array([sym(*E[kernel.E_DG + 3 * k:kernel.E_DG + 3 * k + 3]) for k in range(4)])
        return dme.eigenvector_sensitivity(G, dG, T[kernel.T_F:kernel.T_F + 3], gap_damping)

    def null_vector(self) -> np.ndarray:
        """Unit null vector n [3] of J*, oriented as row₁ × row₂ (continuous in q)."""
        n1, n2, n3, _ = kernel.null_vector(self.kernel_terms())
        return np.array([n1, n2, n3])

    def path_offset(self) -> np.ndarray:
        """The ``path`` modes' reference correction δ [2, m] at the current time (zero in the other modes)."""
        if not self.path_axes:
            return np.zeros(2)
        z = self.controller.state["z"][0]
        ux, uy = self.task.direction.tolist()
        return np.array(kernel.path_offset(self.loop, self.t, z[0], z[1], ux, uy)[:2])

    def motion_direction(self) -> tuple[float, float]:
        """The task's unit direction of hand motion (x, y) [unitless] (``task.direction``)."""
        return self._direction_xy

    # ------------------------------------------------------------------------ step
    def step(self, action: np.ndarray):
        nu_new, clipped, action_clipped = self._checked_action(action)
        if self.torque_mode:  # the joint torque, held over the step's ticks, open loop
            outcome = self.controller.run_torque_step(self._step_count, clipped * self.torque_scales)
            nu_new = np.zeros(N_ARM)
        elif self.path_axes:  # ν and the path action (envs.kernel.path): the reference p_ref + δ
            path_action = np.zeros(2)
            path_action[:self.path_axes] = clipped[N_ARM:]
            outcome = self.controller.run_step(self._step_count, np.concatenate([nu_new, path_action]))
            self.prev_path_action = path_action
            clipped = clipped[:N_ARM]
        else:
            outcome = self.controller.run_step(self._step_count, nu_new)
        if self.estimator is not None:  # the controller's model follows the estimate, step by step
            np.copyto(self.controller_model, self._controller_chain())
        mujoco.mj_forward(self.model, self.data)  # data consistent for policies, rendering and momentum
        self.invalidate_caches()
        self.last_tau = self.data.actuator_force.copy()
        self.nu_prev = nu_new
        self.prev_action = clipped
        self._step_count += 1
        self.t = self._step_count * self.settings.agent_dt  # on the agent grid, free of the ticks' rounding
        self.episode_torque += outcome.torque
        self.episode_torque_l2 += outcome.torque_l2
        self.episode_peak_torque = max(self.episode_peak_torque, outcome.peak_torque)
        self.episode_saturated_ticks += outcome.saturated_ticks
        self.episode_ticks += outcome.ticks
        self.max_hand_error = max(self.max_hand_error, outcome.max_error)
        s = self.settings
        diverged = outcome.diverged
        truncated = (not diverged) and self._step_count >= self.n_steps
        terminated = diverged
        if diverged:
            obs = np.zeros(self.obs_size, dtype=np.float32)
            hand_error = deviation = float("nan")
        else:
            obs = self._get_obs()
            hand_error = outcome.error
            deviation = self._last_deviation
            self.dme_deviation_sum += deviation
        success = rules.is_success(truncated, hand_error, self.max_hand_error, s.success_final_error,
                                   s.success_max_error)
        reward, reward_info = self._get_rew(outcome.torque, hand_error, diverged, terminated or truncated, success)
        info: dict[str, Any] = {
            "torque_integral": outcome.torque,
            "torque_l2_integral": outcome.torque_l2,
            "tau": self.last_tau.copy(),
            "peak_torque": outcome.peak_torque,
            "saturated_ticks": outcome.saturated_ticks,
            "hand_error": hand_error,
            "max_hand_error_step": outcome.max_error,
            "dme_deviation": deviation,
            "nu": nu_new.copy(),
            "action_clipped": action_clipped,
            "diverged": diverged,
            "t": self.t,
            "payload_mass": self.plant.error.payload_mass,
            "payload_estimate": self.payload_estimate,
            **reward_info,
        }
        if self.path_axes:
            info["path_offset"] = self.path_offset()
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
        size = self.action_space.shape[0]
        if not (type(action) is np.ndarray and action.shape == (size,)):
            action = np.asarray(action, dtype=np.float64).reshape(-1)
            if action.shape != (size,):
                raise ValueError(f"action must have shape ({size},), got {np.shape(action)}")
        nu, clipped = np.empty(N_ARM), np.empty(size)
        status = kernel.checked_action(action, self.settings.nu_max, nu, clipped)  # ν = ν_max · clip(action)
        if status < 0:
            raise ValueError(f"action contains NaN or inf: {np.asarray(action).tolist()}")
        return nu, clipped, status == 1

    def _episode_summary(self, success: bool, final_error: float) -> dict[str, Any]:
        return {
            "episode_torque": self.episode_torque,
            "episode_torque_l2": self.episode_torque_l2,
            "episode_peak_torque": self.episode_peak_torque,
            "saturated_fraction": self.episode_saturated_ticks / max(self.episode_ticks, 1),
            "success": bool(success),
            "final_hand_error": final_error,
            "max_hand_error": self.max_hand_error,
            "base_attitude_change": float(self.data.qpos[2] - self.base_attitude0),
            "mean_dme_deviation": self.dme_deviation_sum / max(self.step_count, 1),
        }

    def _get_rew(self, torque_step: float, hand_error: float, diverged: bool, ended: bool,
                 success: bool) -> tuple[float, dict[str, float]]:
        s = self.settings
        reward, r_torque, r_tracking, r_failure = rules.reward_terms(
            torque_step, hand_error, diverged, ended, success, s.torque_weight, s.tracking_weight, s.failure_penalty,
            s.divergence_error)
        return reward, {"reward_torque": r_torque, "reward_tracking": r_tracking, "reward_failure": r_failure}

    # ----------------------------------------------------------------- observation
    def _get_obs(self) -> np.ndarray:
        self._last_deviation = kernel.env_observe(self.controller_model, self.loop, self._task, self.data.qpos,
                                                  self.data.qvel, self._step_count, self.prev_action, self._T,
                                                  self._E, self._obs)
        if self.path_axes:
            z = self.controller.state["z"][0]
            kernel.write_path_observation(self._obs, z[0], z[1], *self.prev_path_action.tolist())
        self._terms_valid = True  # observe filled the terms and the DME sensitivity of this state
        return self._obs.copy()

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
        return momentum(self.model, self.data, self.plant.params)


SpaceManipulatorEnv.__doc__ = SpaceManipulatorEnv.__doc__.replace("{observation_table}", _observation_table()).replace(
    "{settings_table}", EnvSettings.markdown_table().replace("\n", "\n    "))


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
