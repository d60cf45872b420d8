"""Torque ratios between two policies on the same tasks, and their summaries: defined here, once.

A policy's torques on a set of tasks are an array [S] of episode torques ∫Σ|τᵢ|dt [N·m·s], one per
task and aligned by task, NaN where the episode failed (or did not run). The per-task ratio to a
baseline is τ/τ_baseline on each task, and every table of this project summarizes those ratios
(median, p90, max, tasks above 1).

The failed-task rule (the ``failed`` argument):

* ``"drop"`` (the default): the ratio is taken over the tasks both policies solve; a task either
  policy fails is left out. The scoreboard, ``evaluate.compare``, the robustness board and the
  studies report this, beside how many tasks entered it (a policy that fails many tasks shows it in
  its success count, not in its ratio).
* ``"worst"``: a task the policy fails counts as ratio +∞; a task the baseline fails is left out.
  Picking a checkpoint needs this rule: under ``"drop"`` a policy could lower its median by failing
  its hardest tasks. A median above 1 can then mean that half the tasks failed.

Under both rules a task whose baseline torque is not positive is left out (its ratio is undefined),
and a summary over no task is None.

Pure NumPy: ``train/`` and ``evaluate/`` both read it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Hashable, Iterable, Literal, Mapping

import numpy as np

#: The failed-task rules of :func:`paired_ratios` (see the module's docstring).
FAILED_RULES = ("drop", "worst")
Failed = Literal["drop", "worst"]


def torque_array(torque: Mapping[Hashable, float], tasks: Iterable[Hashable]) -> np.ndarray:
    """The torques [N·m·s] of ``torque`` ({task: torque of a successful episode}) on ``tasks`` → [S],
    NaN where the mapping has no entry (the episode failed or did not run)."""
    return np.array([torque.get(task, np.nan) for task in tasks], dtype=float)


def _aligned(torque: np.ndarray, baseline: np.ndarray, failed: str) -> tuple[np.ndarray, np.ndarray]:
    if failed not in FAILED_RULES:
        raise ValueError(f"failed must be one of {FAILED_RULES}, got {failed!r}")
    torque, baseline = np.asarray(torque, dtype=float), np.asarray(baseline, dtype=float)
    if torque.shape != baseline.shape:
        raise ValueError(f"torque {torque.shape} and baseline {baseline.shape} are not aligned by task")
    return torque, baseline


def paired_tasks(torque: np.ndarray, baseline: np.ndarray, failed: Failed = "drop") -> np.ndarray:
    """Which tasks of two aligned torque arrays [S] (NaN: the episode failed) enter the ratio under the
    failed-task rule ``failed`` (see the module's docstring) → bool [S]."""
    torque, baseline = _aligned(torque, baseline, failed)
    keep = np.isfinite(baseline) & (baseline > 0)
    return keep & np.isfinite(torque) if failed == "drop" else keep


def paired_ratios(torque: np.ndarray, baseline: np.ndarray, failed: Failed = "drop") -> np.ndarray:
    """Per-task ratios τ/τ_baseline [K] of two aligned torque arrays [S] (NaN: the episode failed) on the
    tasks of :func:`paired_tasks`, in task order; under ``"worst"`` a failed task's ratio is +∞."""
    torque, baseline = _aligned(torque, baseline, failed)
    keep = paired_tasks(torque, baseline, failed)
    return np.where(np.isfinite(torque), torque, np.inf)[keep] / baseline[keep]


def task_ratios(torque: Mapping[Hashable, float], baseline: Mapping[Hashable, float],
                tasks: Iterable[Hashable] | None = None, failed: Failed = "drop") -> np.ndarray:
    """:func:`paired_ratios` of two {task: torque of a successful episode} mappings on ``tasks`` (default:
    every task either mapping holds, sorted by ``str``; under ``"worst"`` pass the tasks the policy ran)."""
    if tasks is None:
        tasks = sorted(set(torque) | set(baseline), key=str)
    tasks = list(tasks)
    return paired_ratios(torque_array(torque, tasks), torque_array(baseline, tasks), failed)


def median(values: np.ndarray | Iterable[float]) -> float | None:
    """The median of ``values`` (for an even count the mean of the two middle ones); None if empty."""
    values = np.asarray(list(values) if not isinstance(values, np.ndarray) else values, dtype=float)
    return float(np.median(values)) if values.size else None


def ratio_of_medians(torque: np.ndarray, baseline: np.ndarray, paired: bool = False) -> float | None:
    """median(τ)/median(τ_baseline) of two aligned torque arrays [S] (NaN: failed), each median over its
    policy's successful tasks, or with ``paired`` over the tasks both solve; None where undefined."""
    torque, baseline = np.asarray(torque, dtype=float), np.asarray(baseline, dtype=float)
    if paired:
        both = np.isfinite(torque) & np.isfinite(baseline)
        torque, baseline = torque[both], baseline[both]
    top, bottom = median(torque[np.isfinite(torque)]), median(baseline[np.isfinite(baseline)])
    return top / bottom if top is not None and bottom else None


@dataclass(frozen=True)
class RatioSummary:
    """A summary of per-task ratios [K]: ``tasks`` = K, ``solved`` the finite ones (the policy's
    successes among them), ``median``, ``p90`` (linear interpolation; +∞ next to a failed task's +∞),
    ``max`` (None when K = 0) and
    ``above_one``, the tasks with a ratio > 1 (worse than the baseline; a tie at 1 is not)."""

    tasks: int
    solved: int
    median: float | None
    p90: float | None
    max: float | None
    above_one: int


def summarize(ratios: np.ndarray | Iterable[float]) -> RatioSummary:
    """:class:`RatioSummary` of the per-task ratios ``ratios`` [K] (from :func:`paired_ratios`)."""
    r = np.asarray(list(ratios) if not isinstance(ratios, np.ndarray) else ratios, dtype=float)
    if not r.size:
        return RatioSummary(0, 0, None, None, None, 0)
    with np.errstate(invalid="ignore"):  # interpolating towards a failed task's +inf
        p90 = float(np.percentile(r, 90))
    return RatioSummary(tasks=int(r.size), solved=int(np.isfinite(r).sum()), median=float(np.median(r)),
                        p90=np.inf if np.isnan(p90) else p90, max=float(r.max()), above_one=int((r > 1.0).sum()))
