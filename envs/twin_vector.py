"""``SpaceManipulator-v0`` as a ``gymnasium.vector.VectorEnv`` on the twin, for training throughput.

:class:`TwinVectorEnv` runs ``num_envs`` copies of the env's closed loop as rows of one
:class:`envs.twin.Twin` (ideal tracking, float64), each agent step of every row in one compiled
call (``envs.kernel.vector_step``). It keeps the MuJoCo env's interface: the same action (ν/ν_max
[3], clipped), the same 31 observations, reward terms, termination, truncation and episode summary
(``envs.rules``, the one definition both use), and the same task draws. Registered as
``SpaceManipulator-v0``'s ``vector_entry_point``::

    vec = gym.make_vec("envs:SpaceManipulator-v0", num_envs=256, vectorization_mode="vector_entry_point",
                       task="random")

MuJoCo stays the truth: every reported torque is measured in ``SpaceManipulator-v0``. The twin's
joints follow q_d exactly, so observations that see the tracking error differ from the env's
(``tests/test_twin_vector.py`` states the tolerances): q̇ (obs 8–10, 26) is q̇_d rather than
MuJoCo's q̇, and the hand error (obs 12–13) is the ideal-tracking one.

**Seeding.** ``reset(seed=s)`` seeds sub-env i with ``gymnasium.utils.seeding.np_random(s + i)`` and
draws its tasks from that generator with ``envs.tasks.draw_task``, so sub-env i meets the tasks of a
MuJoCo env reset with seed s + i and then reset without a seed. A list of seeds gives one per
sub-env (None: keep that sub-env's generator).

**Autoreset** (``autoreset_mode``, ``metadata["autoreset_mode"]``, Gymnasium 1.x semantics):

* ``NEXT_STEP`` (default, as ``SyncVectorEnv``): a sub-env that ended is reset by the next ``step``,
  whose action it ignores; it returns the new episode's first observation with reward 0 and
  ``terminated = truncated = False``.
* ``SAME_STEP``: an ended sub-env is reset in the same ``step``; ``info["final_obs"]`` (object array)
  and ``info["final_info"]`` hold the ended episode's last observation and info, the returned
  observation is the new episode's first (what SB3-style training wants).
* ``DISABLED``: nothing is reset; ``reset(options={"reset_mask": mask})`` resets chosen sub-envs, and
  stepping an ended one raises ``RuntimeError``.

Infos are dicts of arrays with Gymnasium's ``_key`` masks: the step keys of the env's ``info``
(``torque_integral``, ``tau``, ``hand_error``, ``max_hand_error_step``, ``dme_deviation``, ``nu``,
``action_clipped``, ``diverged``, ``t``, ``reward_torque``, ``reward_tracking``, ``reward_failure``)
for the sub-envs that stepped, the episode summary (``episode_torque``, ``success``,
``final_hand_error``, ``max_hand_error``, ``base_attitude_change``, ``mean_dme_deviation``) for those
that ended, and the reset keys (``task_start``, ``task_target``, ``q0``) for those that were reset.
The twin has no L2 torque, so ``torque_l2_integral`` and ``episode_torque_l2`` are absent.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from envs import kernel, rules
from envs.rules import OBS_NULL
from envs.settings import EnvSettings
from envs.tasks import draw_task
from envs.twin import Twin


class TwinVectorEnv(VectorEnv):
    r"""``num_envs`` sub-envs of ``SpaceManipulator-v0`` on the twin (see the module docstring).

    ## Action Space
    ``Box(-1, 1, (num_envs, 3), float32)``, the env's action per sub-env (ν/ν_max, clipped; NaN or
    inf raise ``ValueError``); in the ``path`` action modes ``(num_envs, 5)`` (``path_along``: 4), the env's
    (the env docstring's action tables). The ``torque`` mode is the MuJoCo env's only.

    ## Observation Space
    ``Box(-100, 100, (num_envs, 31), float32)``, the env's 31 observations per sub-env (zeros after a
    divergence, as the env); 35 in the ``path`` modes.

    ## Arguments
    The env's settings (``envs.settings.EnvSettings`` fields, or ``settings=``), plus:

    | Parameter        | Default     | Description                                                 |
    |------------------|-------------|-------------------------------------------------------------|
    | `num_envs`       | 1           | sub-envs (rows of the twin)                                 |
    | `autoreset_mode` | NEXT_STEP   | ``gymnasium.vector.AutoresetMode`` (or its value)           |

    ``k_p`` and ``k_v`` change nothing here: the twin tracks ideally; so do ``controller_model``,
    ``velocity_noise`` and the mass and inertia ratio ranges (the twin's plant is its chain, the MJCF's
    robot with ``payload_mass`` at the hand). ``render_mode`` must be None.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 render_mode: str | None = None, settings: EnvSettings | None = None, **env_kwargs: Any) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if render_mode is not None:
            raise ValueError(f"the twin vector env does not render; render_mode must be None, got {render_mode!r}")
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}, "
                             f"got {autoreset_mode!r}") from None
        self.settings = EnvSettings.from_kwargs(env_kwargs, settings)
        if self.settings.action_mode == "torque":
            raise ValueError('the twin tracks its reference ideally, so it has no torque mode: action_mode="torque" '
                             "is the MuJoCo env's only")
        self.twin = Twin(self.settings)
        self.num_envs = int(num_envs)
        self.single_observation_space = spaces.Box(-rules.OBS_BOUND, rules.OBS_BOUND, shape=(self.twin.obs_size,),
                                                   dtype=np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(self.twin.action_size,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode,
                         "render_fps": int(round(1.0 / self.settings.agent_dt))}
        self.render_mode = None

        B = self.num_envs
        self._rngs: list[np.random.Generator | None] = [None] * B
        self._states: np.ndarray | None = None
        self._tasks = np.zeros(B, dtype=kernel.TASK_DTYPE)
        self._prev_action = np.zeros((B, 3))
        self._obs = np.zeros((B, self.twin.obs_size))
        self._deviation_sum = np.zeros(B)
        self._ended = np.zeros(B, dtype=bool)  # the sub-env's episode has ended and awaits a reset
        self._attitude0 = np.zeros(B)

    # ------------------------------------------------------------------------- reset
    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every sub-env, or those of ``options["reset_mask"]`` [num_envs] bool.

        Args:
            seed: None (keep each sub-env's generator; a fresh random one the first time), an int s
                (sub-env i: s + i) or a list of num_envs ints or Nones.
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
        elif self._states is None and not mask.all():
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
        return self._obs.astype(np.float32), info

    def _reset_rows(self, mask: np.ndarray) -> dict[str, Any]:
        """New tasks (each from its sub-env's generator), start states and observations for ``mask``'s rows."""
        twin, s = self.twin, self.settings
        rows = np.flatnonzero(mask)
        drawn = [draw_task(s.task, self._rngs[i], twin.mount, twin.params.link_lengths, s.reach_margin)
                 for i in rows]
        new = twin.tasks(np.array([d.q0 for d in drawn]), np.zeros((len(rows), 2)))
        new["delta"] = np.array([d.displacement for d in drawn])
        self._tasks[rows] = new
        fresh = twin.reset(new)
        if self._states is None:
            self._states = fresh
        else:
            self._states[rows] = fresh
        self._prev_action[rows] = 0.0
        self._deviation_sum[rows] = 0.0
        self._ended[rows] = False
        obs, _ = twin.observe(self._states[rows], self._tasks[rows], self._prev_action[rows])
        self._obs[rows] = obs
        return _masked({"task_start": self._tasks["start"].copy(),
                        "task_target": self._tasks["start"] + self._tasks["delta"],
                        "q0": self._tasks["q_start"].copy()}, mask)

    # -------------------------------------------------------------------------- step
    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One agent step of every sub-env, with the autoreset of ``autoreset_mode``.

        Args:
            actions: [num_envs×3] env actions (ν/ν_max).

        Returns:
            observations [num_envs×31] float32, rewards [num_envs] float64, terminated and truncated
            [num_envs] bool, infos (dict of arrays with ``_key`` masks).
        """
        if self._states is None:
            raise RuntimeError("call reset() before step()")
        B = self.num_envs
        mode = self.autoreset_mode
        if mode == AutoresetMode.DISABLED:
            return self.step_rows(actions, np.ones(B, dtype=bool))
        if mode == AutoresetMode.NEXT_STEP:
            to_reset = self._ended.copy()
            obs, reward, terminated, truncated, step_info, end_info, info = self._transition(actions, ~to_reset,
                                                                                          to_reset)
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
            obs[ended] = self._obs[ended]
        return obs, reward, terminated, truncated, info

    def step_rows(self, actions: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                        np.ndarray, dict[str, Any]]:
        """Step only the sub-envs of ``rows`` [num_envs] bool; the others hold still. No autoreset.

        For callers that manage resets themselves (``autoreset_mode`` DISABLED, as the SB3 adapter
        does). Rewards of the rows held are 0 and their step info is masked out.

        Raises:
            RuntimeError: if a row to step has ended (reset it first).
        """
        if self._states is None:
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
        """Step ``rows``, reset ``to_reset`` (not stepped), then gather every sub-env's observation.

        Returns observations, rewards, terminated, truncated, then the step info and the episode
        summary as unmasked [num_envs] arrays, and the reset info (masked).
        """
        B, cfg = self.num_envs, self.settings
        action = np.asarray(actions, dtype=np.float64)
        size = self.twin.action_size
        if action.shape != (B, size):
            raise ValueError(f"actions must have shape ({B}, {size}), got {np.shape(actions)}")
        bad = ~np.isfinite(action).all(axis=1) & rows
        if bad.any():
            raise ValueError(f"actions of sub-env(s) {np.flatnonzero(bad).tolist()} contain NaN or inf")
        reward, terminated, truncated = np.zeros(B), np.zeros(B, dtype=bool), np.zeros(B, dtype=bool)
        info = np.zeros((B, kernel.V_SIZE))
        obs = np.zeros((B, self.twin.obs_size))
        kernel.vector_step(self.twin.chain, self.twin.loop, self._tasks, self._states, np.ascontiguousarray(action),
                           rows, self._prev_action, obs, reward, terminated, truncated, info)
        self._obs[rows] = obs[rows]
        reset_info = self._reset_rows(to_reset) if to_reset is not None and to_reset.any() else {}
        states = self._states
        deviation = info[:, kernel.V_DEVIATION]
        self._deviation_sum += np.where(rows & ~terminated, deviation, 0.0)
        steps = states["step"]
        step_info = {
            "torque_integral": info[:, kernel.V_TORQUE].copy(), "tau": info[:, kernel.V_TAU:kernel.V_TAU + 3].copy(),
            "hand_error": info[:, kernel.V_ERROR].copy(), "max_hand_error_step": info[:, kernel.V_MAX_ERROR].copy(),
            "dme_deviation": deviation.copy(), "nu": cfg.nu_max * self._prev_action,
            "action_clipped": info[:, kernel.V_CLIPPED] > 0.5, "diverged": info[:, kernel.V_DIVERGED] > 0.5,
            "t": steps * cfg.agent_dt, "reward_torque": info[:, kernel.V_REWARDS].copy(),
            "reward_tracking": info[:, kernel.V_REWARDS + 1].copy(), "reward_failure": info[:, kernel.V_REWARDS + 2].copy()}
        ended = terminated | truncated
        end_info = {}
        if ended.any():  # the env's episode summary
            end_info = {
                "episode_torque": states["torque"].copy(), "success": info[:, kernel.V_SUCCESS] > 0.5,
                "final_hand_error": step_info["hand_error"], "max_hand_error": states["max_error"].copy(),
                "base_attitude_change": states["q0"].copy(),
                "mean_dme_deviation": self._deviation_sum / np.maximum(steps, 1)}
        return self._obs.astype(np.float32), reward, terminated, truncated, step_info, end_info, reset_info

    # ------------------------------------------------------------------------ access
    def null_vector(self) -> np.ndarray:
        """Unit null vectors n [num_envs×3] of J* at the current states (float64, as ``env.null_vector()``)."""
        return self._obs[:, OBS_NULL:OBS_NULL + 3].copy()

    @property
    def tasks(self) -> np.ndarray:
        """The current tasks (``envs.kernel.TASK_DTYPE`` records, num_envs rows)."""
        return self._tasks

    @property
    def states(self) -> np.ndarray | None:
        """The twin's current states (``envs.kernel.STATE_DTYPE`` records), None before the first reset."""
        return self._states

    def __repr__(self) -> str:
        return f"TwinVectorEnv(num_envs={self.num_envs}, task={self.settings.task!r})"


def _masked(values: dict[str, np.ndarray], mask: np.ndarray) -> dict[str, np.ndarray]:
    """Gymnasium's vector info layout: each key's array and its ``_key`` mask."""
    out: dict[str, np.ndarray] = {}
    for key, value in values.items():
        out[key] = value
        out["_" + key] = mask.copy()
    return out
