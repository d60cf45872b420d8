"""``SpaceManipulator-v0`` as a ``gymnasium.vector.VectorEnv`` on the torch twin, for training throughput.

:class:`TwinVectorEnv` runs ``num_envs`` copies of the env's closed loop as one batch of
:class:`envs.twin.Twin` (ideal tracking, float64). It keeps the MuJoCo env's interface: the
same action (ν/ν_max [3], clipped), the same 31 observations (the table in
``SpaceManipulatorEnv``'s docstring, the DME features of eqs. 7–19 included), the same reward
terms, termination, truncation and episode summary, and the same task draws. Registered as
``SpaceManipulator-v0``'s ``vector_entry_point``::

    vec = gym.make_vec("envs:SpaceManipulator-v0", num_envs=256, vectorization_mode="vector_entry_point",
                       task="random", compile=True)

MuJoCo stays the truth: every reported torque is measured in ``SpaceManipulator-v0``. The
twin's joints follow q_d exactly, so observations that see the tracking error differ from
the env's (``tests/test_twin_vector.py`` states the tolerances): q̇ (obs 8–10, 26) is q̇_d
rather than MuJoCo's q̇, and the hand error (obs 12–13) is the ideal-tracking one.

**Seeding.** ``reset(seed=s)`` seeds sub-env i with ``gymnasium.utils.seeding.np_random(s + i)``
and draws its tasks from that generator with ``envs.tasks.sample_random_task``, so sub-env i
meets the tasks of a MuJoCo env reset with seed s + i and then reset without a seed. A list of
seeds gives one per sub-env (None: keep that sub-env's generator).

**Autoreset** (``autoreset_mode``, ``metadata["autoreset_mode"]``, Gymnasium 1.x semantics):

* ``NEXT_STEP`` (default, as ``SyncVectorEnv``): a sub-env that ended is reset by the next
  ``step``, whose action it ignores; it returns the new episode's first observation with
  reward 0 and ``terminated = truncated = False``.
* ``SAME_STEP``: an ended sub-env is reset in the same ``step``; ``info["final_obs"]`` (object
  array) and ``info["final_info"]`` hold the ended episode's last observation and info, the
  returned observation is the new episode's first (what SB3-style training wants).
* ``DISABLED``: nothing is reset; ``reset(options={"reset_mask": mask})`` resets chosen
  sub-envs, and stepping an ended one raises ``RuntimeError``.

Infos are dicts of arrays with Gymnasium's ``_key`` masks: the step keys of the env's ``info``
(``torque_integral``, ``tau``, ``hand_error``, ``max_hand_error_step``, ``dme_deviation``,
``nu``, ``action_clipped``, ``diverged``, ``t``, ``reward_torque``, ``reward_tracking``,
``reward_failure``) for the sub-envs that stepped, the episode summary (``episode_torque``,
``success``, ``final_hand_error``, ``max_hand_error``, ``base_attitude_change``,
``mean_dme_deviation``) for those that ended, and the reset keys (``task_start``,
``task_target``, ``q0``) for those that were reset. The twin has no L2 torque, so
``torque_l2_integral`` and ``episode_torque_l2`` are absent.

**Compilation.** ``compile=True`` runs each control tick and the observation through
``torch.compile``: at 256 sub-envs a step takes 12 ms instead of 83 ms eagerly (one core), at
a one-off compile of 0.5–1 min per process and batch size, which about 500 steps earn back.
The default, None, compiles from :data:`COMPILE_MIN_ENVS` sub-envs up (training); smaller
batches (tests, checks) stay eager, where a step costs about the same at any batch size.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from envs.dynamics import SINGULAR_DAMPING, SINGULAR_SIGMA
from envs.space_manipulator import DEFAULT_XML, OBS_BOUND, OBS_SIZE, SpaceManipulatorEnv
from envs.tasks import reference_task, sample_random_task
from envs.twin import ChainConstants, Twin, TwinSettings, TwinState, TwinTasks, null_vector

Tensor = torch.Tensor

#: ``compile=None`` compiles from this many sub-envs up.
COMPILE_MIN_ENVS = 64
#: ε of the DME sensitivity's gap damping, as ``SpaceManipulatorEnv._get_obs`` (``axis_sensitivity()``).
GAP_DAMPING = 1e-3


# ------------------------------------------------------------------------ DME features
def damped_gram_inverse(J: Tensor) -> Tensor:
    """(J*J*ᵀ + μ²I)⁻¹ [B×2×2] for J* [B×2×3], with the μ of ``FreeFloatingTerms.pinv``
    (μ = 0 unless σ_min(J*) < ``SINGULAR_SIGMA``), so that J*⁺ = J*ᵀ (J*J*ᵀ + μ²I)⁻¹."""
    A = J @ J.mT
    a, b, c = A[:, 0, 0], A[:, 0, 1], A[:, 1, 1]
    top = 0.5 * (a + c) + torch.sqrt(0.25 * (a - c) ** 2 + b * b)  # largest eigenvalue of J*J*ᵀ
    sigma2 = (a * c - b * b) / top  # smallest, σ_min²
    mu2 = torch.clamp(1.0 - torch.clamp(sigma2, min=0.0) / SINGULAR_SIGMA**2, min=0.0) * SINGULAR_DAMPING**2
    a, c = a + mu2, c + mu2
    det = a * c - b * b
    return torch.stack([torch.stack([c, -b], 1), torch.stack([-b, a], 1)], 1) / det[:, None, None]


def chain_derivatives(const: ChainConstants, q: Tensor, F: Tensor, dq: Tensor) -> tuple[Tensor, Tensor]:
    """Directional derivatives of J* (base frame) and H* along joint motions dq [B×3], at fixed attitude.

    The closed forms of ``envs.twin`` in matrix form: θ = P q̄ (base frame, θ_0 = 0),
    K_kl = D_kl cos(θ_k − θ_l) + I_k δ_kl, M̄ = Pᵀ K P, F = −M̄_0q / M̄_00,
    H* = M̄_qq − M̄_0qᵀ M̄_0q / M̄_00 and J* = U⊥ diag(W) P Ȳ with U⊥'s columns u_k^⊥ and
    Ȳ = [F; I]; differentiated by hand along dθ = P [0; dq]. Exact (tested against
    ``FreeFloatingDynamics.reduced_derivatives``) and fused by ``torch.compile``; forward-mode
    autograd took 40 ms per call eagerly at 256 rows and broke the compiled graph.

    Args:
        const: the chain's constants.
        q: [B×3] joint angles [rad].
        F: [B×3] the attitude row at q.
        dq: [B×3] the direction [rad].

    Returns:
        dJ: [B×2×3] ∂J*/∂q · dq (base frame) [m/rad]; dH: [B×3×3] ∂H*/∂q · dq [kg·m²/rad].
    """
    zero = torch.zeros_like(q[:, :1])
    theta = torch.cumsum(torch.cat([zero, q], 1), 1)  # [B×4] absolute angles, base frame
    dtheta = torch.cumsum(torch.cat([zero, dq], 1), 1)
    diff = theta[:, :, None] - theta[:, None, :]
    D = const.D.to(q.dtype)
    dK = -D * torch.sin(diff) * (dtheta[:, :, None] - dtheta[:, None, :])
    K = D * torch.cos(diff) + torch.diag(const.inertia.to(q.dtype))
    P = torch.tril(torch.ones(4, 4, dtype=q.dtype))
    M, dM = P.T @ K @ P, P.T @ dK @ P
    m00, m, dm00, dm = M[:, 0, 0, None], M[:, 0, 1:], dM[:, 0, 0, None], dM[:, 0, 1:]
    # F = −m/m00 (eq. 16) and H* = M̄_qq − m mᵀ/m00, m = M̄_0q, differentiated
    dF = -dm / m00 + m * (dm00 / m00**2)
    dm_m = dm[:, :, None] * m[:, None, :]
    m_m = m[:, :, None] * m[:, None, :]
    dH = dM[:, 1:, 1:] - (dm_m + dm_m.mT) / m00[:, :, None] + m_m * (dm00 / m00**2)[:, :, None]
    Ybar = torch.cat([F[:, None, :], torch.eye(3, dtype=q.dtype).expand(len(q), 3, 3)], 1)  # [B×4×3]
    dYbar = torch.cat([dF[:, None, :], torch.zeros_like(Ybar[:, 1:])], 1)
    cos, sin = torch.cos(theta), torch.sin(theta)
    W = const.W.to(q.dtype)
    U_perp = torch.stack([-sin, cos], 1) * W  # [B×2×4] columns W_k u_k^⊥
    dU_perp = -torch.stack([cos, sin], 1) * (W * dtheta)[:, None, :]  # d(u^⊥) = −u dθ
    dJ = dU_perp @ P @ Ybar + U_perp @ P @ dYbar
    return dJ, dH


def wrap_axis(angle: Tensor) -> Tensor:
    """``envs.dme.wrap_axis`` on tensors: axis angles mapped to (−π/2, π/2]."""
    wrapped = torch.remainder(angle + 0.5 * math.pi, math.pi) - 0.5 * math.pi
    return torch.where(wrapped == -0.5 * math.pi, 0.5 * math.pi, wrapped)


def dme_features(const: ChainConstants, q: Tensor, J: Tensor, H: Tensor, F: Tensor,
                 gap_damping: float = GAP_DAMPING) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """The env's DME observations of B states, batched (``SpaceManipulatorEnv.axis_sensitivity``).

    Works in the base frame: G = R G_b Rᵀ with R = R(q0), so the eigenvalues and every
    φ⊥ᵀ ∂G φ are the base frame's, and the axis angle is α_b + q0.

    Args:
        const: the chain's constants.
        q: [B×3] joint angles [rad].
        J, H, F: J* [B×2×3] (base frame), H* [B×3×3] and F [B×3] at q.
        gap_damping: ε of ``envs.dme.eigenvector_sensitivity``.

    Returns:
        alpha_b: [B] major axis angle in the base frame [rad] (mod π).
        lam_min, lam_max: [B] eigenvalues of G.
        n: [B×3] unit null vector of J*.
        dalpha_ds: [B] ∂α/∂s = (∂α/∂q)·n, the axis turn per unit null motion, base rotation included.
    """
    n = null_vector(J)
    gram_inv = damped_gram_inverse(J)
    P = J.mT @ gram_inv  # J*⁺ [B×3×2], damped as FreeFloatingTerms.pinv
    Bm = H @ P
    G = Bm.mT @ Bm  # eq. 7
    a, b, c = G[:, 0, 0], G[:, 0, 1], G[:, 1, 1]
    mean, radius = 0.5 * (a + c), torch.sqrt(0.25 * (a - c) ** 2 + b * b)
    lam_min, lam_max = mean - radius, mean + radius
    alpha_b = 0.5 * torch.atan2(2.0 * b, a - c) + 0.5 * math.pi  # envs.dme.major_axis
    phi = torch.stack([torch.cos(alpha_b), torch.sin(alpha_b)], 1)
    phi_perp = torch.stack([-phi[:, 1], phi[:, 0]], 1)

    # ∂G along n as envs.dme.dme_derivatives: dB = (dH* − B dJ*) J*⁺ + H*(I − J*⁺J*) dJ*ᵀ A⁻¹, dG = dBᵀB + BᵀdB
    dJ, dH = chain_derivatives(const, q, F, n)
    HN = H - Bm @ J
    dB = (dH - Bm @ dJ) @ P + HN @ dJ.mT @ gram_inv
    dBtB = dB.mT @ Bm
    dG_n = dBtB + dBtB.mT
    dG_0 = torch.stack([torch.stack([-2.0 * b, a - c], 1), torch.stack([a - c, 2.0 * b], 1)], 1)  # ∂G/∂q0 = SG − GS

    # envs.dme.eigenvector_sensitivity: a^k = φ⊥ᵀ ∂G/∂q̃_k φ / (λ_i − λ_j), damped (eqs. 9, 14)
    eps = gap_damping * (lam_min.abs() + lam_max.abs())
    gap = lam_min - lam_max
    denom = gap * gap + eps * eps
    inv_gap = torch.where(denom > 0, gap / torch.where(denom > 0, denom, 1.0), 0.0)

    def along(dG: Tensor) -> Tensor:
        return (phi_perp * (dG @ phi[:, :, None])[:, :, 0]).sum(1) * inv_gap

    # eq. 19 along n: Σ_j n_j (a^j + a^0 F_j); the env's |φ⊥|² factor is 1 to rounding
    dalpha_ds = (along(dG_n) + along(dG_0) * (F * n).sum(1)) * (phi_perp * phi_perp).sum(1)
    return alpha_b, lam_min, lam_max, n, dalpha_ds


def observation(const: ChainConstants, cfg: TwinSettings, q: Tensor, qdot: Tensor, q0: Tensor, J: Tensor, H: Tensor,
                F: Tensor, hand_b: Tensor, step: Tensor, start: Tensor, delta: Tensor, com: Tensor, direction: Tensor,
                prev_action: Tensor) -> Tensor:
    """``SpaceManipulatorEnv._get_obs`` of B twin states: [B×32] float64, the 31 observations
    (unclipped) and |δ| [rad] (the env's ``info["dme_deviation"]``).

    The state's tensors are :class:`envs.twin.TwinState`'s (``terms`` in the base frame),
    the task's :class:`envs.twin.TwinTasks`'; ``direction`` [B×2] is the unit direction of
    each task's line and ``prev_action`` [B×3] the previous env action.
    """
    t = step.to(torch.float64) * cfg.agent_dt
    tau = torch.clamp(t / cfg.duration, 0.0, 1.0)  # envs.tasks.MinimumJerkProfile
    s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
    ds = 30.0 * tau**2 * (1.0 - tau) ** 2 / cfg.duration
    p_ref, v_ref = start + delta * s[:, None], delta * ds[:, None]
    cos0, sin0 = torch.cos(q0), torch.sin(q0)
    hand = com + torch.stack([cos0 * hand_b[:, 0] - sin0 * hand_b[:, 1],
                              sin0 * hand_b[:, 0] + cos0 * hand_b[:, 1]], 1)
    alpha_b, lam_min, lam_max, n, dalpha_ds = dme_features(const, q, J, H, F)
    alpha = wrap_axis(alpha_b + q0)  # the inertial frame's axis (G turns with the base)
    delta_axis = wrap_axis(alpha - torch.atan2(direction[:, 1], direction[:, 0]))  # envs.dme.signed_axis_deviation
    ratio = torch.clamp(lam_max, min=1e-300) / torch.clamp(lam_min, min=1e-300)
    target = start + delta
    obs = torch.cat([
        cos0[:, None], sin0[:, None], torch.cos(q), torch.sin(q), qdot, (t / cfg.duration)[:, None],
        (p_ref - hand) / 0.05, v_ref * 4.0, (target - hand) / 2.0, direction,
        torch.sin(2 * delta_axis)[:, None], torch.cos(2 * delta_axis)[:, None], (torch.log(ratio) / 5.0)[:, None],
        n, (n * qdot).sum(1, keepdim=True), dalpha_ds[:, None], prev_action, delta_axis.abs()[:, None],
    ], dim=1)
    return obs


def observe(twin: Twin, state: TwinState, tasks: TwinTasks, prev_action: Tensor | None = None) -> Tensor:
    """The 31 env observations [B×31] float64 (unclipped) of twin states; ``prev_action``
    [B×3] defaults to the state's previous ν / ν_max."""
    direction = tasks.delta / torch.linalg.vector_norm(tasks.delta, dim=1, keepdim=True)
    prev = state.nu / twin.settings.nu_max if prev_action is None else prev_action
    T = state.terms
    out = observation(twin.const, twin.settings, state.q, state.qdot, state.q0, T.J, T.H, T.F, T.hand, state.step,
                      tasks.start, tasks.delta, tasks.com, direction, prev)
    return out[:, :OBS_SIZE]


# ------------------------------------------------------------------------- the vector env
class TwinVectorEnv(VectorEnv):
    r"""``num_envs`` sub-envs of ``SpaceManipulator-v0`` on the batched twin (see the module docstring).

    ## Action Space
    ``Box(-1, 1, (num_envs, 3), float32)``, the env's action per sub-env (ν/ν_max, clipped;
    NaN or inf raise ``ValueError``).

    ## Observation Space
    ``Box(-100, 100, (num_envs, 31), float32)``, the env's 31 observations per sub-env
    (zeros after a divergence, as the env).

    ## Arguments
    The env's (``SpaceManipulatorEnv``, validated by it), plus:

    | Parameter        | Default     | Description                                                 |
    |------------------|-------------|-------------------------------------------------------------|
    | `num_envs`       | 1           | sub-envs (rows of the twin's batch)                         |
    | `compile`        | None        | ``torch.compile`` the ticks; None: when num_envs ≥ 64       |
    | `autoreset_mode` | NEXT_STEP   | ``gymnasium.vector.AutoresetMode`` (or its value)           |

    ``k_p`` and ``k_v`` are accepted for the env's kwargs but change nothing: the twin tracks
    ideally. ``render_mode`` must be None.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 1,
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
        compile: bool | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if render_mode is not None:
            raise ValueError(f"the twin vector env does not render; render_mode must be None, got {render_mode!r}")
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}, "
                             f"got {autoreset_mode!r}") from None
        # The MuJoCo env validates every setting and owns the model, the spaces and the task rules.
        probe = SpaceManipulatorEnv(
            task=task, duration=duration, agent_dt=agent_dt, control_dt=control_dt, nu_max=nu_max, k_e=k_e,
            k_p=k_p, k_v=k_v, reach_margin=reach_margin, divergence_error=divergence_error,
            success_final_error=success_final_error, success_max_error=success_max_error,
            torque_weight=torque_weight, tracking_weight=tracking_weight, failure_penalty=failure_penalty,
            xml_file=xml_file)
        self.num_envs = int(num_envs)
        self.compile = self.num_envs >= COMPILE_MIN_ENVS if compile is None else bool(compile)
        if self.compile:  # one compiled graph per batch size and twin: leave room for several in a process
            torch._dynamo.config.recompile_limit = max(torch._dynamo.config.recompile_limit, 32)
        self.twin = Twin.from_env(probe, compile=self.compile)
        self.settings = self.twin.settings
        self.task_name = task
        self.single_observation_space = probe.observation_space
        self.single_action_space = probe.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode,
                         "render_fps": probe.metadata["render_fps"]}
        self.render_mode = None
        probe.close()
        self._observe = torch.compile(self._observe_kernel, dynamic=False) if self.compile else self._observe_kernel

        B = self.num_envs
        self._rngs: list[np.random.Generator | None] = [None] * B
        self._state: TwinState | None = None
        self._tasks: TwinTasks | None = None
        self._direction: Tensor | None = None  # [B×2] unit direction of each task's line
        self._prev_action = np.zeros((B, 3))
        self._deviation_sum = np.zeros(B)
        self._ended = np.zeros(B, dtype=bool)  # the sub-env's episode has ended and awaits a reset
        self._null = np.zeros((B, 3))

    # ------------------------------------------------------------------------- reset
    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every sub-env, or those of ``options["reset_mask"]`` [num_envs] bool.

        Args:
            seed: None (keep each sub-env's generator; a fresh random one the first time),
                an int s (sub-env i: s + i) or a list of num_envs ints or Nones.
            options: only ``{"reset_mask": np.ndarray of bool}``; the twin takes no task options.

        Returns:
            observations [num_envs×31] float32 and the reset info (masked to the reset sub-envs).
        """
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if options:
            raise ValueError(f"unknown reset option(s) {sorted(options)}; the twin vector env takes only "
                             f"'reset_mask' (its tasks come from the seeds)")
        B = self.num_envs
        if mask is None:
            mask = np.ones(B, dtype=bool)
        elif not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (B,):
            raise ValueError(f"options['reset_mask'] must be a bool numpy array of shape ({B},), got {mask!r}")
        elif not mask.any():
            raise ValueError("options['reset_mask'] must select at least one sub-env")
        elif self._state is None and not mask.all():
            raise ValueError("the first reset must reset every sub-env (no reset_mask)")
        if seed is None:
            seeds: list[int | None] = [None] * B
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            super().reset(seed=int(seed))
            seeds = [int(seed) + i for i in range(B)]
        else:
            seeds = list(seed)
            if len(seeds) != B:
                raise ValueError(f"a list of seeds must have num_envs = {B} entries, got {len(seeds)}")
        for i in np.flatnonzero(mask):
            if seeds[i] is not None or self._rngs[i] is None:
                self._rngs[i], _ = seeding.np_random(None if seeds[i] is None else int(seeds[i]))
        info = self._reset_rows(mask)
        obs, _ = self._observations()
        return obs, info

    def _reset_rows(self, mask: np.ndarray) -> dict[str, Any]:
        """New tasks (each from its sub-env's generator) and start states for ``mask``'s rows."""
        twin = self.twin
        rows = np.flatnonzero(mask)
        lengths = twin.params.link_lengths
        drawn = [reference_task(twin.mount, lengths) if self.task_name == "reference"
                 else sample_random_task(self._rngs[i], twin.mount, lengths, self.settings.reach_margin)
                 for i in rows]
        new = twin.tasks(np.array([d.q0 for d in drawn]), np.zeros((len(rows), 2)))
        new.target = new.start + torch.as_tensor(np.array([d.displacement for d in drawn]), dtype=torch.float64)
        if self._tasks is None:
            self._tasks = new
        else:
            index = torch.as_tensor(rows)
            for name in ("q_start", "start", "target", "com"):
                getattr(self._tasks, name)[index] = getattr(new, name)
        delta = self._tasks.delta
        self._direction = delta / torch.linalg.vector_norm(delta, dim=1, keepdim=True)
        fresh = twin.reset(self._tasks)
        self._state = fresh if self._state is None else fresh.where(torch.as_tensor(mask), self._state)
        self._prev_action[mask] = 0.0
        self._deviation_sum[mask] = 0.0
        self._ended[mask] = False
        return _masked({"task_start": self._tasks.start.numpy().copy(),
                        "task_target": self._tasks.target.numpy().copy(),
                        "q0": self._tasks.q_start.numpy().copy()}, mask)

    # -------------------------------------------------------------------------- step
    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One agent step of every sub-env, with the autoreset of ``autoreset_mode``.

        Args:
            actions: [num_envs×3] env actions (ν/ν_max).

        Returns:
            observations [num_envs×31] float32, rewards [num_envs] float64, terminated and
            truncated [num_envs] bool, infos (dict of arrays with ``_key`` masks).
        """
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        B = self.num_envs
        mode = self.autoreset_mode
        if mode == AutoresetMode.DISABLED:
            return self.step_rows(actions, np.ones(B, dtype=bool))
        if mode == AutoresetMode.NEXT_STEP:
            to_reset = self._ended.copy()
            obs, reward, terminated, truncated, step_info, end_info, info = self._transition(
                actions, ~to_reset, to_reset)
            ended = terminated | truncated
            self._ended = ended
            info.update(_masked(step_info, ~to_reset))
            info.update(_masked(end_info, ended))
            return obs, reward, terminated, truncated, info
        # SAME_STEP: the ended episodes' last observation and info go to final_obs / final_info
        obs, reward, terminated, truncated, step_info, end_info, info = self._transition(actions, np.ones(B, bool))
        ended = terminated | truncated
        info.update(_masked(step_info, ~ended))
        if ended.any():
            final_obs = np.full(B, None, dtype=object)
            for i in np.flatnonzero(ended):
                final_obs[i] = obs[i].copy()
            info.update(final_obs=final_obs, _final_obs=ended.copy(), _final_info=ended.copy(),
                        final_info={**_masked(step_info, ended), **_masked(end_info, ended)})
            info.update(self._reset_rows(ended))
            fresh, _ = self._observations()
            obs[ended] = fresh[ended]
        return obs, reward, terminated, truncated, info

    def step_rows(self, actions: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                        np.ndarray, dict[str, Any]]:
        """Step only the sub-envs of ``rows`` [num_envs] bool; the others hold still. No autoreset.

        For callers that manage resets themselves (``autoreset_mode`` DISABLED, as the SB3
        adapter does). Rewards of the rows held are 0 and their step info is masked out.

        Raises:
            RuntimeError: if a row to step has ended (reset it first).
        """
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        rows = np.asarray(rows, dtype=bool)
        if (rows & self._ended).any():
            raise RuntimeError(f"sub-env(s) {np.flatnonzero(rows & self._ended).tolist()} have ended; reset them "
                               f"with reset(options={{'reset_mask': mask}}) before stepping them")
        obs, reward, terminated, truncated, step_info, end_info, info = self._transition(actions, rows)
        ended = terminated | truncated
        self._ended |= ended
        info.update(_masked(step_info, rows))
        info.update(_masked(end_info, ended))
        return obs, reward, terminated, truncated, info

    def _transition(self, actions: np.ndarray, rows: np.ndarray, to_reset: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict, dict, dict]:
        """Step ``rows``, reset ``to_reset`` (not stepped), then observe every sub-env once.

        Returns observations, rewards, terminated, truncated, then the step info and the
        episode summary as unmasked [num_envs] arrays, and the reset info (masked).
        """
        B, cfg = self.num_envs, self.settings
        action = np.asarray(actions, dtype=np.float64)
        if action.shape != (B, 3):
            raise ValueError(f"actions must have shape ({B}, 3), got {np.shape(actions)}")
        bad = ~np.isfinite(action).all(axis=1) & rows
        if bad.any():
            raise ValueError(f"actions of sub-env(s) {np.flatnonzero(bad).tolist()} contain NaN or inf")
        clipped = np.clip(action, -1.0, 1.0)
        before = self._state
        after, result = self.twin.step(before, self._tasks, torch.from_numpy(clipped))
        if not rows.all():
            after = after.where(torch.from_numpy(rows), before)
        self._state = after
        alive, steps = after.alive.numpy(), after.step.numpy()
        diverged = rows & ~alive
        truncated = rows & alive & (steps >= cfg.n_steps)
        terminated = diverged
        ended = terminated | truncated
        self._prev_action[rows] = clipped[rows]
        reset_info = self._reset_rows(to_reset) if to_reset is not None and to_reset.any() else {}
        obs, deviation = self._observations()
        obs[diverged] = 0.0  # as the env, after a divergence

        torque = result.torque.numpy()
        hand_error = np.where(diverged, np.nan, result.error.numpy())
        deviation = np.where(diverged, np.nan, deviation)
        self._deviation_sum += np.where(rows & ~diverged, deviation, 0.0)
        max_error = after.max_error.numpy()
        success = truncated & (hand_error < cfg.success_final_error) & (max_error <= cfg.success_max_error)
        # SpaceManipulatorEnv._get_rew
        reward_torque = -cfg.torque_weight * torque
        error = np.where(diverged, cfg.divergence_error, hand_error)
        reward_tracking = -cfg.tracking_weight * (error / 0.05) ** 2
        reward_failure = np.where(ended & ~success, -cfg.failure_penalty, 0.0)
        reward = np.where(rows, reward_torque + reward_tracking + reward_failure, 0.0)
        step_info = {
            "torque_integral": torque, "tau": result.tau.numpy().copy(), "hand_error": hand_error,
            "max_hand_error_step": result.max_error.numpy().copy(), "dme_deviation": deviation,
            "nu": cfg.nu_max * clipped, "action_clipped": (clipped != action).any(axis=1), "diverged": diverged,
            "t": steps * cfg.agent_dt, "reward_torque": reward_torque, "reward_tracking": reward_tracking,
            "reward_failure": reward_failure}
        end_info = {}
        if ended.any():  # SpaceManipulatorEnv._episode_summary
            end_info = {
                "episode_torque": after.torque.numpy().copy(), "success": success, "final_hand_error": hand_error,
                "max_hand_error": max_error.copy(), "base_attitude_change": after.q0.numpy().copy(),
                "mean_dme_deviation": self._deviation_sum / np.maximum(steps, 1)}
        return obs, reward, terminated, truncated, step_info, end_info, reset_info

    # ------------------------------------------------------------------- observation
    def null_vector(self) -> np.ndarray:
        """Unit null vectors n [num_envs×3] of J* at the current states (float64, as ``env.null_vector()``)."""
        return self._null.copy()

    def _observations(self) -> tuple[np.ndarray, np.ndarray]:
        """(observations [B×31] float32, |δ| [B] float64) of the current states; caches n."""
        s, t = self._state, self._tasks
        out = self._observe(s.q, s.qdot, s.q0, s.terms.J, s.terms.H, s.terms.F, s.terms.hand, s.step,
                            t.start, t.delta, t.com, self._direction, torch.from_numpy(self._prev_action))
        out = out.numpy()
        self._null = out[:, 23:26].copy()
        obs = np.clip(out[:, :OBS_SIZE], -OBS_BOUND, OBS_BOUND).astype(np.float32)
        return obs, out[:, OBS_SIZE].copy()

    def _observe_kernel(self, q: Tensor, qdot: Tensor, q0: Tensor, J: Tensor, H: Tensor, F: Tensor, hand_b: Tensor,
                        step: Tensor, start: Tensor, delta: Tensor, com: Tensor, direction: Tensor,
                        prev_action: Tensor) -> Tensor:
        return observation(self.twin.const, self.settings, q, qdot, q0, J, H, F, hand_b, step, start, delta, com,
                           direction, prev_action)

    # ------------------------------------------------------------------------ access
    @property
    def tasks(self) -> TwinTasks | None:
        """The current tasks (:class:`envs.twin.TwinTasks`, num_envs rows), None before the first reset."""
        return self._tasks

    @property
    def state(self) -> TwinState | None:
        """The twin's current states (:class:`envs.twin.TwinState`), None before the first reset."""
        return self._state

    def __repr__(self) -> str:
        return f"TwinVectorEnv(num_envs={self.num_envs}, task={self.task_name!r}, compile={self.compile})"


def _masked(values: dict[str, np.ndarray], mask: np.ndarray) -> dict[str, np.ndarray]:
    """Gymnasium's vector info layout: each key's array and its ``_key`` mask."""
    out: dict[str, np.ndarray] = {}
    for key, value in values.items():
        out[key] = value
        out["_" + key] = mask.copy()
    return out
