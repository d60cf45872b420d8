r"""The limit cache: each task's limit OCP solved, its torques and their MuJoCo replay, per problem.

A *problem* is one :class:`~policies.limit.ocp.LimitConfig` under a name (:data:`PROBLEMS`):

| name       | the OCP                                                                     |
|------------|-----------------------------------------------------------------------------|
| `tube`     | the env's success rules with a margin: hand within 4.5 cm, ending within 0.9 cm |
| `exact`    | the hand exactly on the reference at the intervals' ends, ending within 0.9 cm |
| `tube@L`   | `tube` with \|τᵢ\| ≤ L N·m (:data:`TORQUE_LIMITS`: the torque-limit board's)      |

The margins (5 mm of the 5 cm tube, 1 mm of the 1 cm end) cover the hand's motion between the OCP's
nodes, where the tube is not imposed, and keep every replay inside the env's rules.

The file is ``{"problems": {name: {"config": LimitConfig as JSON, "tasks": {task_key: entry}}}}``;
an entry's key is ``policies.optimal.cache.task_key(env, "nominal")``: the task on the MJCF's robot
without a torque limit (the limit's own torque bound is the problem's). An entry holds the seed, the
torques [N, 3] (N·m, rounded to :data:`TORQUE_DECIMALS` decimals: what the ``limit`` policy replays), their
MuJoCo replay (``episode_torque`` [N·m·s], errors [m], success), pinv's and the cache's (``optimal``) MuJoCo
torques on the task, and IPOPT's objective, status and times. The shipped file
(:data:`DEFAULT_CACHE`) is built by ``python -m policies.limit.build``; a task solved on demand goes to
the user's (:func:`user_cache_path`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tempfile
from typing import Any

from policies.limit.config import LimitConfig, config_dict

DEFAULT_CACHE = os.path.join(os.path.dirname(os.path.dirname(__file__)), "pretrained", "limit_cache.json")
#: The torque limits [N·m] whose ``tube@L`` problems the shipped cache holds (``evaluate.torque_limits``' board).
TORQUE_LIMITS = (50.0, 30.0, 20.0)
#: Decimals [N·m] the stored torques keep.
TORQUE_DECIMALS = 7

_BASE = {"tube": LimitConfig(tube=0.045, final=0.009), "exact": LimitConfig(tube=0.0, final=0.009)}


def user_cache_path() -> str:
    """Where ``limit`` stores the tasks it solves on demand (``$XDG_CACHE_HOME`` or ``~/.cache``)."""
    root = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(root, "space-manipulator", "limit_cache.json")


def problem_config(name: str) -> LimitConfig:
    """The OCP of problem ``name`` (``tube``, ``exact``, or ``tube@L`` / ``exact@L`` with L in N·m).

    Raises:
        ValueError: for an unknown name or a bad limit.
    """
    base, _, limit = str(name).partition("@")
    if base not in _BASE:
        raise ValueError(f"unknown limit problem {name!r}; expected 'tube', 'exact', or either with '@L' (L in N·m)")
    if not limit:
        return _BASE[base]
    try:
        value = float(limit)
    except ValueError:
        raise ValueError(f"limit problem {name!r}: {limit!r} is not a torque in N·m") from None
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"limit problem {name!r}: the torque limit must be a positive finite N·m")
    return dataclasses.replace(_BASE[base], torque_limit=value)


def problem_name(base: str, torque_limit: float) -> str:
    """``base`` at ``torque_limit`` [N·m]: ``tube@30`` (``base`` itself at inf)."""
    return base if math.isinf(torque_limit) else f"{base}@{torque_limit:g}"


def shipped_problems() -> tuple[str, ...]:
    """The problems the shipped cache holds, in the order the build solves them."""
    return ("tube", "exact", *(problem_name("tube", limit) for limit in TORQUE_LIMITS))


class LimitCacheError(ValueError):
    """A limit cache file that cannot be read."""


def read(path: str) -> dict[str, dict[str, Any]]:
    """{problem: {"config": …, "tasks": {task_key: entry}}}; empty when the file does not exist.

    Raises:
        LimitCacheError: the file does not parse, or is not of this layout.
    """
    if not os.path.isfile(path):
        return {}
    try:
        with open(path) as f:
            data = json.load(f)
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise LimitCacheError(f"{path} does not parse as JSON ({err})") from None
    problems = data.get("problems") if isinstance(data, dict) else None
    if not isinstance(problems, dict) or not all(
            isinstance(p, dict) and isinstance(p.get("tasks"), dict) and isinstance(p.get("config"), dict)
            for p in problems.values()):
        raise LimitCacheError(f"{path} is not a limit cache: expected {{'problems': {{name: {{config, tasks}}}}}}")
    return problems


def write(path: str, problems: dict[str, dict[str, Any]]) -> None:
    """Write the cache atomically (a temporary file renamed over ``path``), problems and tasks sorted."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    ordered = {name: {"config": p["config"], "tasks": dict(sorted(p["tasks"].items(), key=_by_seed))}
               for name, p in sorted(problems.items())}
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".limit_cache.", suffix=".json")
    with os.fdopen(fd, "w") as f:
        json.dump({"problems": ordered}, f, indent=None, separators=(",", ":"))
        f.write("\n")
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)


def _by_seed(item: tuple[str, dict[str, Any]]) -> tuple[int, str]:
    seed = item[1].get("seed")
    return (-1 if seed is None else int(seed), item[0])


def store(path: str, name: str, entries: list[dict[str, Any]]) -> None:
    """Add ``entries`` (each with its ``task_key``) to problem ``name`` of the cache at ``path``."""
    problems = read(path)
    problem = problems.setdefault(name, {"config": config_dict(problem_config(name)), "tasks": {}})
    for entry in entries:
        problem["tasks"][entry["task_key"]] = entry
    write(path, problems)


_READ: dict[str, tuple[float, int, dict[str, dict[str, Any]]]] = {}


def _read_once(path: str) -> dict[str, dict[str, Any]]:
    """:func:`read`, parsed again only when the file changes (its time and size): for lookups, not to edit."""
    try:
        stat = os.stat(path)
    except FileNotFoundError:
        return {}
    held = _READ.get(path)
    if held is None or held[:2] != (stat.st_mtime, stat.st_size):
        held = _READ[path] = (stat.st_mtime, stat.st_size, read(path))
    return held[2]


def lookup(name: str, key: str, paths: tuple[str, ...]) -> dict[str, Any] | None:
    """Problem ``name``'s entry for ``key`` in the first of ``paths`` that holds it (None: in none)."""
    for path in paths:
        try:
            problem = _read_once(path).get(name)
        except LimitCacheError:
            if path == DEFAULT_CACHE:
                raise
            continue
        if problem and key in problem["tasks"]:
            return problem["tasks"][key]
    return None


def entries_summary(entries: list[dict[str, Any]]) -> dict[str, Any]:
    """The statistics of cache entries (one problem's): counts, limit / pinv and limit / the cache over the
    successful replays, |replay / objective − 1|, the replays' worst errors [mm] and peak |τ| [N·m], and IPOPT's
    CPU seconds per task (its warm starts together) and per solve, per warm start (its solves' CPU seconds and
    the tasks it won), and the largest state drift between MuJoCo and the OCP's nodes [m, rad]; each spread is
    median, min, max and p90."""
    import numpy as np

    ok = [e for e in entries if e["replay"]["success"]]
    cache = np.array([e["episode_torque"] / e["optimal_torque"] for e in ok])
    cpu = np.array([e["cpu_time"] for e in entries])
    per_solve = np.array([t["cpu_time"] for e in entries for t in e["tried"].values()])
    return {
        "tasks": len(entries), "successes": len(ok), "converged": sum(e["converged"] for e in entries),
        "limit_over_pinv": _spread([e["episode_torque"] / e["pinv_torque"] for e in ok]),
        "limit_over_cache": _spread(cache), "above_cache": int((cache > 1).sum()),
        "max_abs_drift": max(abs(e["drift"]) for e in entries),
        "max_error_max_mm": 1e3 * max(e["replay"]["max_error"] for e in entries),
        "final_error_max_mm": 1e3 * max(e["replay"]["final_error"] for e in entries),
        "peak_torque": _spread([e["replay"]["peak_torque"] for e in entries]),
        "cpu_per_task_s": _spread(cpu), "cpu_per_solve_s": _spread(per_solve),
        "cpu_total_min": float(cpu.sum() / 60), "solves_over_60s": int((per_solve > 60).sum()),
        "state_drift": _spread([e["state_drift"] for e in entries]),
        "by_warm_start": {w: {"cpu_s": _spread(c), "over_60s": int((c > 60).sum()),
                              "won": sum(e["warm_start"] == w for e in entries)}
                          for w in dict.fromkeys(w for e in entries for w in e["tried"])
                          for c in [np.array([e["tried"][w]["cpu_time"] for e in entries if w in e["tried"]])]},
    }


def _spread(values: Any) -> dict[str, float]:
    import numpy as np

    values = np.asarray(values, dtype=float)
    return {"median": float(np.median(values)), "min": float(values.min()), "max": float(values.max()),
            "p90": float(np.percentile(values, 90))}
