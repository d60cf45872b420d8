"""A set of solved tasks stored compactly: the training set of the learned policy.

A set is a folder of part files ``seeds_FIRST-LAST.npz`` (one per solved chunk) plus
``meta.json`` (the solver and env settings that produced them). Each part holds, per task:

| array                   | shape        | meaning                                              |
|-------------------------|--------------|------------------------------------------------------|
| ``seed``                | [N] int64    | random-task seed (``reset(seed=s)`` of ``task="random"``) |
| ``coefficients``        | [N×n_coef]   | the optimal null-speed B-spline [rad/s]              |
| ``episode_torque``      | [N]          | its MuJoCo replay's ``episode_torque`` [N·m·s]       |
| ``pinv_torque``         | [N]          | the zero action's, in MuJoCo [N·m·s]                 |
| ``success``             | [N] bool     | the replay's ``success``                             |
| ``restart``             | [N] int8     | the winning start, an index into ``RESTART_KINDS``   |
| ``twin_torque``         | [N]          | the exact twin's torque of the same profile [N·m·s]  |
| ``base_attitude_change``| [N]          | the replay's base rotation [rad]                     |

Parts are written atomically, so an interrupted run loses at most the chunks in flight, and
:func:`solved_seeds` tells a resumed run what to skip.
"""

from __future__ import annotations

import glob
import json
import os
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from policies.optimal.cache import CachedProfile
from policies.optimal.config import RESTART_KINDS

META_FILE = "meta.json"
FIELDS = ("seed", "coefficients", "episode_torque", "pinv_torque", "success", "restart", "twin_torque",
          "base_attitude_change")


@dataclass
class ProfileSet:
    """The arrays of the module table (all parts concatenated, sorted by seed)."""

    seed: np.ndarray
    coefficients: np.ndarray
    episode_torque: np.ndarray
    pinv_torque: np.ndarray
    success: np.ndarray
    restart: np.ndarray
    twin_torque: np.ndarray
    base_attitude_change: np.ndarray

    def __len__(self) -> int:
        return len(self.seed)

    @property
    def ratio(self) -> np.ndarray:
        """Optimum / pinv torque per task."""
        return self.episode_torque / self.pinv_torque

    @property
    def restart_kind(self) -> list[str]:
        return [RESTART_KINDS[int(i)] for i in self.restart]

    def select(self, mask_or_index: Any) -> "ProfileSet":
        return ProfileSet(**{name: getattr(self, name)[mask_or_index] for name in FIELDS})

    @classmethod
    def from_results(cls, results: list[CachedProfile]) -> "ProfileSet":
        if any(r.seed is None for r in results):
            raise ValueError("a profile set holds random tasks only (the reference task has no seed)")
        return cls(seed=np.array([r.seed for r in results], dtype=np.int64),
                   coefficients=np.array([r.coefficients for r in results], dtype=np.float64),
                   episode_torque=np.array([r.episode_torque for r in results]),
                   pinv_torque=np.array([r.pinv_torque for r in results]),
                   success=np.array([r.success for r in results], dtype=bool),
                   restart=np.array([RESTART_KINDS.index(r.restart_kind) for r in results], dtype=np.int8),
                   twin_torque=np.array([r.twin_torque for r in results]),
                   base_attitude_change=np.array([r.base_attitude_change for r in results]))


def part_name(seeds: np.ndarray) -> str:
    return f"seeds_{int(seeds.min())}-{int(seeds.max())}.npz"


def write_part(folder: str, part: ProfileSet) -> str:
    """Write one chunk's results atomically; returns the file's path."""
    os.makedirs(folder, exist_ok=True)
    path = os.path.join(folder, part_name(part.seed))
    tmp = f"{path}.tmp{os.getpid()}.npz"
    np.savez_compressed(tmp, **asdict(part))
    os.replace(tmp, path)
    return path


def load(folder: str) -> ProfileSet:
    """Every part of a set, concatenated and sorted by seed (duplicates: the last part's)."""
    paths = sorted(glob.glob(os.path.join(folder, "seeds_*.npz")))
    if not paths:
        raise FileNotFoundError(f"no solved tasks (seeds_*.npz) in {folder}")
    parts = []
    for path in paths:
        with np.load(path) as data:
            missing = [name for name in FIELDS if name not in data]
            if missing:
                raise ValueError(f"{path} is not a profile-set part (missing {', '.join(missing)})")
            parts.append({name: data[name] for name in FIELDS})
    merged = {name: np.concatenate([p[name] for p in parts]) for name in FIELDS}
    _, last = np.unique(merged["seed"][::-1], return_index=True)
    keep = len(merged["seed"]) - 1 - last  # the last occurrence of each seed, in seed order
    return ProfileSet(**{name: merged[name][keep] for name in FIELDS})


def solved_seeds(folder: str) -> set[int]:
    """Seeds already solved in ``folder`` (empty if it does not exist)."""
    if not os.path.isdir(folder) or not glob.glob(os.path.join(folder, "seeds_*.npz")):
        return set()
    return {int(s) for s in load(folder).seed}


def read_meta(folder: str) -> dict[str, Any] | None:
    path = os.path.join(folder, META_FILE)
    if not os.path.isfile(path):
        return None
    with open(path) as f:
        return json.load(f)


def write_meta(folder: str, meta: dict[str, Any]) -> None:
    """Record the settings; refuse to mix a set's parts with ones made under other settings."""
    meta = json.loads(json.dumps(meta))  # as read back (tuples become lists)
    existing = read_meta(folder)
    if existing is not None and existing != meta:
        changed = sorted(k for k in set(existing) | set(meta) if existing.get(k) != meta.get(k))
        raise ValueError(f"{folder} was solved with other settings ({', '.join(changed)}); use another folder")
    os.makedirs(folder, exist_ok=True)
    with open(os.path.join(folder, META_FILE), "w") as f:
        json.dump(meta, f, indent=1, sort_keys=True)
        f.write("\n")
