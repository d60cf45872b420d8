"""Stable-Baselines3 ``VecEnv`` on the twin vector env (:class:`envs.twin_vector.TwinVectorEnv`).

PPO trains on the compiled twin with the MuJoCo env's action semantics: the agent acts
through a :class:`policies.action_modes.ActionSpec` (the same maps ``train.wrappers.ActionModeWrapper``
applies to one MuJoCo env, here on [num_envs] arrays), and every finished episode is reset at
once, with its last observation in ``info["terminal_observation"]`` and
``info["TimeLimit.truncated"]`` on truncation, as SB3's ``DummyVecEnv`` does. With
``info_keywords`` it also records episodes as SB3's ``Monitor`` (``info["episode"]``), so that
its wrapper chain matches the MuJoCo evaluation env's for ``EvalCallback``'s normalization sync.

Residual modes need the expert inside the twin and are refused. Evaluation (``EvalCallback``,
``python -m evaluate``) stays on the MuJoCo env.

With ``relative_reward`` = c > 0 the torque term of each step becomes −c · torque / τ_pinv,
τ_pinv being the task's zero-action torque in the twin (one batched rollout of the new tasks
after each reset, on a twin with a 50 ms tick), so that an episode's torque
return is −c × its ratio to pinv, as ``train.wrappers.RelativeTorqueReward`` gives on MuJoCo.
"""

from __future__ import annotations

import time
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

from envs.twin_vector import TwinVectorEnv
from policies.action_modes import ActionSpec, task_features

#: Info keys summed over the env steps of one agent action (as ``ActionModeWrapper.SUMMED``).
SUMMED = ("torque_integral", "reward_torque", "reward_tracking", "reward_failure")
#: Per-step info keys copied into each sub-env's info dict (floats or bools).
STEP_KEYS = ("hand_error", "max_hand_error_step", "dme_deviation", "action_clipped", "diverged", "t")
#: Episode-summary keys added when a sub-env's episode ends.
END_KEYS = ("episode_torque", "success", "final_hand_error", "max_hand_error", "base_attitude_change",
            "mean_dme_deviation")


class TwinVecEnv(VecEnv):
    """``num_envs`` twin sub-envs for SB3, acting through an action mode.

    Observation: the env's 31 (plus the null speed s in the stateful modes, as
    ``ActionModeWrapper``), float32. Action: ``Box(-1, 1, (agent_dim,))``. One ``step`` runs
    ``spec.hold`` env steps ("null_knots", "null_spline"; fewer for a sub-env whose episode ends), summing the
    rewards and :data:`SUMMED` info keys; the mode's env action is rounded to float32 as
    ``ActionDecoder`` does. Seeds (``seed()``) reach the twin's sub-envs at the next ``reset``,
    sub-env i getting seed + i as in ``make_vec_env``.

    Args:
        num_envs: sub-envs (rows of the twin's batch).
        spec: what the agent's action means (default: the env's own "joint" action).
        task: "reference" or "random".
        info_keywords: None, or record each finished episode in ``info["episode"]`` as SB3's
            ``Monitor`` does: return "r", length "l" (agent steps), wall time "t" since creation
            [s], and these episode-summary keys (e.g. "episode_torque", "success").
        relative_reward: c of the relative torque reward (0: the env's own torque term).
        **env_kwargs: ``SpaceManipulator-v0`` keyword arguments.

    Raises:
        ValueError: for a residual ``spec``, or bad env settings.
    """

    def __init__(self, num_envs: int, spec: ActionSpec | None = None, task: str = "random",
                 info_keywords: Sequence[str] | None = None, relative_reward: float = 0.0, **env_kwargs: Any) -> None:
        spec = spec or ActionSpec()
        if spec.residual:
            raise ValueError("the twin vector env does not run residual actions (their expert reads the MuJoCo "
                             "simulator); train residual modes with vec_env 'mujoco'")
        self.action_spec = spec
        self.twin_env = TwinVectorEnv(num_envs, task=task, autoreset_mode=AutoresetMode.DISABLED, **env_kwargs)
        spec.check_episode(self.twin_env.settings.n_steps)
        obs_space = spec.observation_space(self.twin_env.single_observation_space)
        action_space = gym.spaces.Box(-1.0, 1.0, shape=(spec.agent_dim,), dtype=np.float32)
        super().__init__(num_envs, obs_space, action_space)
        self.speed = np.zeros(num_envs)  # the null-speed state s [env-action units] per sub-env
        self._actions: np.ndarray | None = None
        self._obs: np.ndarray | None = None  # the env's observations [num_envs×31]
        self.info_keywords = None if info_keywords is None else tuple(info_keywords)
        unknown = sorted(set(self.info_keywords or ()) - set(END_KEYS))
        if unknown:
            raise ValueError(f"info_keywords {unknown} are not episode-summary keys ({', '.join(END_KEYS)})")
        if not np.isfinite(relative_reward) or relative_reward < 0:
            raise ValueError(f"relative_reward must be a non-negative number, got {relative_reward!r}")
        self.relative_reward = float(relative_reward)
        self.pinv_torque = np.ones(num_envs)
        self._baseline_twin = None
        self._start_time = time.time()
        self._returns = np.zeros(num_envs)
        self._lengths = np.zeros(num_envs, dtype=int)

    # ----------------------------------------------------------------------- VecEnv
    def reset(self) -> VecEnvObs:
        if any(self._options):
            raise ValueError(f"the twin vector env takes no reset options, got {self._options}")
        seed = None if all(s is None for s in self._seeds) else list(self._seeds)
        obs, info = self.twin_env.reset(seed=seed)
        self._reset_seeds()
        self._reset_options()
        self.speed[:] = 0.0
        self._returns[:] = 0.0
        self._lengths[:] = 0
        self._obs = obs
        self.reset_infos = _rows(info, self.num_envs)
        self._update_baseline(np.ones(self.num_envs, dtype=bool))
        return self._agent_obs(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        B, spec = self.num_envs, self.action_spec
        actions = np.asarray(self._actions, dtype=np.float64).reshape(B, spec.agent_dim)
        if not np.isfinite(actions).all():
            raise ValueError(f"actions of sub-env(s) {np.flatnonzero(~np.isfinite(actions).all(1)).tolist()} "
                             f"contain NaN or inf")
        total = np.zeros(B)
        sums = {key: np.zeros(B) for key in SUMMED}
        last = {key: np.zeros(B, dtype=bool if key in ("action_clipped", "diverged", "success") else float)
                for key in STEP_KEYS + END_KEYS}
        active = np.ones(B, dtype=bool)
        terminated, truncated = np.zeros(B, dtype=bool), np.zeros(B, dtype=bool)
        obs = self._obs
        for phase in range(spec.hold):
            null_vector = self.twin_env.null_vector() if spec.action_mode != "joint" else None
            env_action, speed = spec.mode_step(actions, self.speed, null_vector, phase)
            self.speed = np.where(active, speed, self.speed)
            obs, reward, term, trunc, info = self.twin_env.step_rows(np.asarray(env_action, dtype=np.float32), active)
            if self.relative_reward:  # the torque term relative to the task's pinv torque
                relative = -self.relative_reward * info["torque_integral"] / self.pinv_torque
                reward = np.where(active, reward - info["reward_torque"] + relative, reward)
                info = {**info, "reward_torque": np.where(active, relative, info["reward_torque"])}
            total += reward
            for key in SUMMED:
                sums[key] += np.where(active, info[key], 0.0)
            for key in STEP_KEYS:
                np.copyto(last[key], info[key], where=active)
            for key in END_KEYS:
                if key in info:
                    np.copyto(last[key], info[key], where=info["_" + key])
            terminated |= term
            truncated |= trunc
            active &= ~(term | trunc)
            if not active.any():
                break
        done = terminated | truncated
        self._returns += total
        self._lengths += 1
        agent_obs = self._agent_obs(obs)
        columns = {**{k: v.tolist() for k, v in last.items() if k in STEP_KEYS},
                   **{k: v.tolist() for k, v in sums.items()}}
        infos = [dict(zip(columns, values)) for values in zip(*columns.values())]
        if done.any():
            ended = np.flatnonzero(done)
            for i in ended:
                infos[i].update({key: last[key][i].item() for key in END_KEYS})
                infos[i]["terminal_observation"] = agent_obs[i].copy()
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                if self.info_keywords is not None:  # as stable_baselines3.common.monitor.Monitor
                    infos[i]["episode"] = {"r": round(float(self._returns[i]), 6), "l": int(self._lengths[i]),
                                           "t": round(time.time() - self._start_time, 6),
                                           **{key: infos[i][key] for key in self.info_keywords}}
            self._returns[done] = 0.0
            self._lengths[done] = 0
            obs, reset_info = self.twin_env.reset(options={"reset_mask": done})
            self._update_baseline(done)
            self.speed[done] = 0.0
            rows = _rows(reset_info, B)
            for i in ended:
                self.reset_infos[i] = rows[i]
            agent_obs = self._agent_obs(obs)
        for i in np.flatnonzero(~done):
            infos[i]["TimeLimit.truncated"] = False
        self._obs = obs
        return np.asarray(agent_obs, dtype=np.float32), total.astype(np.float32), done, infos

    def _update_baseline(self, rows: np.ndarray) -> None:
        """τ_pinv of the (new) tasks of ``rows``: their zero-action episodes on a 50 ms twin."""
        if not self.relative_reward:
            return
        if self._baseline_twin is None:
            self._baseline_twin = self.twin_env.twin.with_tick(0.05)
        twin = self._baseline_twin
        tasks = self.twin_env.tasks[rows]
        out = twin.rollout(tasks, np.zeros((len(tasks), twin.n_steps)))
        self.pinv_torque[rows] = np.maximum(out.torque, 1e-9)

    def _agent_obs(self, obs: np.ndarray) -> np.ndarray:
        """The agent's observations for the env's [num_envs×31] (the task's features from the twin's tasks)."""
        task = None
        if self.action_spec.task_features:
            tasks = self.twin_env.tasks
            task = task_features(tasks["q_start"], tasks["delta"])
        return self.action_spec.observe(obs, self.speed, task)

    def close(self) -> None:
        self.twin_env.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The twin vector env's attribute, once per index (the sub-envs share one object)."""
        value = getattr(self.twin_env, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of the twin vector env (all sub-envs at once; ``indices`` must cover them)."""
        if len(list(self._get_indices(indices))) != self.num_envs:
            raise ValueError("the twin's sub-envs share one object: set_attr applies to all of them")
        setattr(self.twin_env, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        raise NotImplementedError(f"env_method({method_name!r}): the twin's sub-envs are rows of one batch, "
                                  f"not env objects")

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]


def _rows(info: dict[str, Any], num_envs: int) -> list[dict[str, Any]]:
    """Gymnasium's masked dict of arrays → one dict per sub-env (only its unmasked keys)."""
    rows: list[dict[str, Any]] = [{} for _ in range(num_envs)]
    for key, value in info.items():
        if key.startswith("_"):
            continue
        mask = info.get("_" + key, np.ones(num_envs, dtype=bool))
        for i in np.flatnonzero(mask):
            rows[i][key] = value[i].copy() if isinstance(value[i], np.ndarray) else value[i]
    return rows
