"""Optima measured in MuJoCo: the replay of a profile, the task key, and the JSON caches.

What a cache stores is the MuJoCo replay of the solver's best profile (:func:`measure`): the env's
``episode_torque``, the metric every policy is scored by. Two caches are read: the shipped one
(:data:`DEFAULT_CACHE`, reference task and evaluation seeds 1000–1099, written only by
``python -m policies.solve_optimal``) and the user's (:func:`user_cache_path`, under
``~/.cache/space-manipulator``), where ``optimal`` stores the tasks it solves on demand.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from dataclasses import asdict, dataclass, fields
from typing import Any

import gymnasium as gym
import numpy as np

from policies.base import rollout, unwrap
from policies.optimal.basis import agent_step_basis
from policies.optimal.solver import Solution

DEFAULT_CACHE = os.path.join(os.path.dirname(os.path.dirname(__file__)), "pretrained", "optimal_cache.json")


def user_cache_path() -> str:
    """Where ``optimal`` stores the optima it solves on demand (``$XDG_CACHE_HOME`` or ``~/.cache``)."""
    root = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(root, "space-manipulator", "optimal_cache.json")


#: Whose optimum a key names (:func:`task_key`): the env's as it is, the task on the MJCF's robot (unloaded,
#: the shipped cache's), or the task on the episode's plant with a controller that knows it.
PLANS = ("controller", "nominal", "plant")
#: Settings the episode's plant stands for in a key (its payload and ratios, as drawn).
_PLANT_SETTINGS = ("payload_mass", "mass_ratio_range", "inertia_ratio_range")


def task_key(env: gym.Env, plan: str = "controller") -> str:
    """Hash of the task, every env setting that changes the rollout, the MJCF robot's parameters and the
    episode's plant (its payload and ratios, where it is not the MJCF's robot), for ``plan`` (:data:`PLANS`):
    the env's own, or the same task under ``EnvSettings.nominal()`` on the MJCF's robot ("nominal") or on
    the episode's plant ("plant"). On the MJCF's robot without model error all three are the keys of old."""
    if plan not in PLANS:
        raise ValueError(f"unknown plan {plan!r}; expected one of {PLANS}")
    base = unwrap(env)
    settings = (base.settings if plan == "controller" else base.settings.nominal()).rollout_dict()
    settings.pop("xml_file")  # the plant enters through its parameters and time step, not its path
    for name in ("action_mode", "torque_scale"):  # a task's optimum and limit do not depend on the action's form
        settings.pop(name, None)
    for name in _PLANT_SETTINGS:
        settings.pop(name, None)
    payload = {
        "q0": np.round(base.task.q0, 12).tolist(), "target": np.round(base.task.target, 12).tolist(),
        "settings": settings, "timestep": float(base.model.opt.timestep),
        "params": [base.params.masses.tolist(), base.params.inertias_zz.tolist(), base.params.link_lengths.tolist(),
                   base.params.mount_offset],
    }
    if plan != "nominal" and not base.plant.error.is_nominal:
        payload["plant"] = base.plant.error.as_options()
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:16]


_KEY_ENVS: dict[str, gym.Env] = {}


def task_key_for(seed: int | None, **env_kwargs: Any) -> str:
    """:func:`task_key` of random-task ``seed`` (None: the reference task) under ``env_kwargs``."""
    import envs  # noqa: F401

    task = "reference" if seed is None else "random"
    name = json.dumps([task, env_kwargs], sort_keys=True)
    if name not in _KEY_ENVS:
        _KEY_ENVS[name] = gym.make("envs:SpaceManipulator-v0", task=task, **env_kwargs).unwrapped
    env = _KEY_ENVS[name]
    env.reset(seed=seed)
    return task_key(env)


# ---------------------------------------------------------------------------- replay
def replay(env: gym.Env, coefficients: np.ndarray) -> dict[str, Any]:
    """The env's final info for the profile ``coefficients`` on the env's current task and plant (MuJoCo): the
    null speed's [n_coef], or in the ``path`` modes [n_coef · C], C = 1 + ``path_axes`` channels interleaved
    (``policies.optimal.solver.profiles``)."""
    from policies.optimal.policy import NullProfilePolicy
    from policies.optimal.solver import profiles

    base = unwrap(env)
    channels = 1 + base.path_axes
    coefficients = np.asarray(coefficients, dtype=float)
    basis = agent_step_basis(len(coefficients) // channels, base.settings)
    return rollout(env, NullProfilePolicy(profiles(basis, coefficients[None], channels)[0]), base.replay_options())


@dataclass
class CachedProfile:
    """One task's optimum as stored in the cache; torques are MuJoCo-measured [N·m·s].

    Attributes:
        task_key: :func:`task_key` of the task and env settings.
        seed: the random-task seed (None: the reference task).
        n_coef, coefficients: the profile: its B-spline coefficients per channel, and the coefficients
            ([n_coef], or [n_coef · C] interleaved in the ``path`` modes: ``policies.optimal.solver.profiles``).
        episode_torque: the MuJoCo replay's ``episode_torque``.
        pinv_torque: the zero action's, on the same task.
        success: the replay's ``success``.
        restart_kind: which start won (``zero``, ``rns``, ``initial`` or ``random``).
        twin_torque: the exact twin's torque of the same profile.
        base_attitude_change: the replay's base rotation [rad].
    """

    task_key: str
    seed: int | None
    n_coef: int
    coefficients: list[float]
    episode_torque: float
    pinv_torque: float
    success: bool
    restart_kind: str
    twin_torque: float
    base_attitude_change: float

    @property
    def ratio(self) -> float:
        return self.episode_torque / self.pinv_torque


def measure(env: gym.Env, solution: Solution, seed: int | None) -> CachedProfile:
    """Replay ``solution`` on the env's current task in MuJoCo: the first candidate whose replay
    succeeds (the best one's, unsuccessful, if none does)."""
    from policies.pinv import PseudoInverse

    base = unwrap(env)
    key = task_key(env)
    pinv = rollout(env, PseudoInverse(), base.replay_options())["episode_torque"]
    candidates = solution.candidates or [(solution.coefficients, solution.twin_torque, solution.twin_success,
                                          solution.restart, solution.kind)]
    tried = []
    for candidate in candidates:
        tried.append((candidate, replay(env, candidate[0])))
        if tried[-1][1]["success"]:
            break
    (coefficients, twin_torque, _, _, kind), info = tried[-1] if tried[-1][1]["success"] else tried[0]
    return CachedProfile(task_key=key, seed=seed, n_coef=len(coefficients) // (1 + base.path_axes),
                         coefficients=[float(v) for v in coefficients], episode_torque=float(info["episode_torque"]),
                         pinv_torque=float(pinv), success=bool(info["success"]), restart_kind=kind,
                         twin_torque=float(twin_torque), base_attitude_change=float(info["base_attitude_change"]))


# ----------------------------------------------------------------------------- files
#: The fields every cache entry holds (:class:`CachedProfile`); an entry without them is of another layout.
ENTRY_FIELDS = tuple(f.name for f in fields(CachedProfile))


class CacheError(ValueError):
    """A cache file that cannot be read: it does not parse, or it is not {task_key: entry}."""


_WARNED: set[str] = set()
_SILENT = False


def _warn_once(message: str) -> None:
    """One line on stderr per message and process (none in a process that :func:`silence_warnings`)."""
    if not _SILENT and message not in _WARNED:
        _WARNED.add(message)
        print(f"warning: {message}", file=sys.stderr, flush=True)


def silence_warnings() -> None:
    """No cache warnings from this process (a pool's worker, whose parent has said them once)."""
    global _SILENT
    _SILENT = True


def read_cache_file(path: str) -> dict[str, dict[str, Any]]:
    """Every entry of a cache file, {task_key: entry}, of any layout (e.g. an older cache to compare with).

    Raises:
        CacheError: the file does not parse as JSON, or is not an object of objects.
    """
    try:
        with open(path) as f:
            data = json.load(f)
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise CacheError(f"{path} does not parse as JSON ({err})") from None
    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise CacheError(f"{path} is not a cache: expected {{task_key: entry}}")
    return data


def _read_entries(path: str) -> tuple[dict[str, dict[str, Any]], int]:
    """{task_key: entry} of the entries of the current layout, and how many others the file holds."""
    data = read_cache_file(path)
    current = {k: v for k, v in data.items() if all(name in v for name in ENTRY_FIELDS)}
    return current, len(data) - len(current)


def load_cache(path: str, strict: bool = True) -> dict[str, dict[str, Any]]:
    """The cache as {task_key: entry}; empty if the file does not exist.

    Args:
        path: the JSON file.
        strict: a file that cannot be read raises (the shipped cache); with ``strict=False`` (a user
            cache) it is one warning line naming the file and is read as empty, and entries of an
            older layout are left out with one warning, so that their tasks are solved again.

    Raises:
        CacheError: with ``strict``, the file does not parse or holds entries of another layout.
    """
    if not os.path.exists(path):
        return {}
    try:
        entries, foreign = _read_entries(path)
    except CacheError as err:
        if strict:
            raise
        _warn_once(f"{err}; read as empty, its tasks are solved again")
        return {}
    if foreign:
        message = f"{path}: {foreign} entries lack fields of {', '.join(ENTRY_FIELDS)} (an older layout)"
        if strict:
            raise CacheError(message)
        _warn_once(f"{message}; left out, their tasks are solved again")
    return entries


def store_results(path: str, results: list[CachedProfile]) -> None:
    """Add or replace tasks in a user cache file (written atomically, keys sorted).

    A file that cannot be read is kept beside the new one as ``<path>.unreadable``, not overwritten.
    """
    try:
        cache, _ = _read_entries(path) if os.path.exists(path) else ({}, 0)
    except CacheError:
        os.replace(path, f"{path}.unreadable")
        cache = {}
    for result in results:
        cache[result.task_key] = asdict(result)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w") as f:
        json.dump(cache, f, indent=1, sort_keys=True)
        f.write("\n")
    os.replace(tmp, path)
