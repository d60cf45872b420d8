"""The scoreboard: many policies × tasks (× env settings), in parallel if asked, aggregated into one table.

Episodes are independent (each resets its env with its own seed), so the numbers do not
depend on ``workers`` or on the order the pool finishes them. Each worker process builds
its own envs and policies from the specs; nothing with MuJoCo handles crosses processes.

Torque ``∫Σ|τᵢ|dt`` [N·m·s] counts only successful episodes; a per-task ratio to the
baseline counts only tasks that both policies solve (``envs.metrics``' default rule).
"""

from __future__ import annotations

import csv
import math
import os
import statistics
from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence

import numpy as np

from envs import metrics
from envs.seeds import EVALUATION_SEEDS, VALIDATION_SEEDS
from evaluate.pool import PoolOutcome, run_jobs, run_serial
from evaluate.rollout import LIMIT_KEYS, load_policy, make_env, run_episode
from policies import LimitPolicy, OptimalControl, Policy
from policies.optimal.cache import silence_warnings
from policies.registry import BASELINE, LIMIT

TASK_SETS = ("reference", "random")
REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def portable_path(path: str) -> str:
    """``path`` relative to the repository when it lies inside it (as in a fresh clone), else absolute."""
    path = os.path.abspath(path)
    try:
        inside = os.path.commonpath([path, REPO_ROOT]) == REPO_ROOT
    except ValueError:  # another drive
        inside = False
    return os.path.relpath(path, REPO_ROOT).replace(os.sep, "/") if inside else path


@dataclass
class PolicyEntry:
    """One policy on the scoreboard.

    Attributes:
        spec: as given on the command line (``dme``, ``ppo:runs/x``).
        label: unique short name for tables and figures.
        kwargs: constructor keyword arguments for ``make_policy``.
        model_path: resolved model folder (ppo) or cache file (optimal); None otherwise.
    """

    spec: str
    label: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    model_path: str | None = None

    def build(self) -> Policy:
        return load_policy(self.spec, **self.kwargs)


@dataclass(frozen=True)
class Job:
    """One episode to run: policy ``label`` on task set ``task`` with reset seed ``seed``, in the env of
    settings variant ``variant`` ("": the default env)."""

    index: int
    label: str
    task: str
    seed: int | None
    variant: str = ""


def make_jobs(labels: Sequence[str], task_sets: dict[str, list[int | None]],
              variants: Sequence[str] = ("",)) -> list[Job]:
    """All (variant, policy, task, seed) episodes, task-major so a pool spreads policies evenly."""
    jobs = []
    for variant in variants:
        for task, seeds in task_sets.items():
            for seed in seeds:
                for label in labels:
                    jobs.append(Job(len(jobs), label, task, seed, variant))
    return jobs


# ------------------------------------------------------------------------ workers
# Per-process caches: a worker builds each env and policy once and reuses it.
_ENTRIES: dict[str, PolicyEntry] = {}
_POLICIES: dict[str, Policy] = {}
_ENVS: dict[tuple[str, str], Any] = {}
_VARIANTS: dict[str, dict[str, Any]] = {"": {}}


def _init_worker(entries: list[PolicyEntry], single_thread: bool,
                 variants: dict[str, dict[str, Any]] | None = None) -> None:
    _ENTRIES.clear()
    _ENTRIES.update({e.label: e for e in entries})
    _POLICIES.clear()
    _ENVS.clear()
    _VARIANTS.clear()
    _VARIANTS.update(variants or {"": {}})
    if single_thread:  # a pool's worker
        silence_warnings()  # the parent has said each cache warning once
        # Several workers on few cores: one torch thread each avoids oversubscription.
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        try:
            import torch

            torch.set_num_threads(1)
        except ImportError:
            pass


def run_job(job: Job) -> dict[str, Any]:
    """Run one job in this process (policy and env cached per process); a result row."""
    entry = _ENTRIES[job.label]
    policy = _POLICIES.get(job.label)
    if policy is None:
        policy = _POLICIES[job.label] = entry.build()
    env_key = (job.task, job.variant, tuple(sorted(getattr(policy, "env_kwargs", {}).items())))
    env = _ENVS.get(env_key)
    if env is None:  # in the settings the policy acts in (the limit's torque mode)
        env = _ENVS[env_key] = make_env(job.task, policy, **_VARIANTS[job.variant])
    row: dict[str, Any] = {"index": job.index, "policy": job.label, "spec": entry.spec}
    if job.variant:
        row["variant"] = job.variant
    decisions = getattr(policy, "decision_seconds", None)  # a planner's wall time per decision, the first first
    decided = len(decisions) if decisions is not None else 0
    try:
        result = run_episode(policy, env, seed=job.seed)
    except KeyError as err:
        if not isinstance(policy, (OptimalControl, LimitPolicy)):
            raise
        # Task not in the optimal-control or limit cache and solving (minutes) was not requested.
        reason = str(err).strip("'\"").replace(REPO_ROOT + os.sep, "")  # committed rows hold no absolute path
        row.update(status="skipped", reason=reason, task=job.task, seed=job.seed)
        return row
    row.update(status="ok", reason="")
    # every row reports the episode's peak |τᵢ| of any tick; a variant that sets a torque limit its saturation too
    row.update(result.row(LIMIT_KEYS if "torque_limit" in _VARIANTS[job.variant] else LIMIT_KEYS[:1]))
    if decisions is not None and len(decisions) > decided:
        row[DECISION_MS] = [1000.0 * d for d in decisions[decided:]]  # timings: kept out of results.json
    return row


DECISION_MS = "decision_ms"  # key of a planner's decision times [ms] in an episode's row, the first first


def decision_times(rows: Sequence[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Pop the decision times out of ``rows``: {policy: {first_median_ms, first_max_ms (the episodes'
    first decisions), later_median_ms, later_p99_ms, later_max_ms (every decision after the first; absent
    where there is none), episode_median_ms, episode_max_ms (all of an episode's decisions), episodes}}, on one core each."""
    times: dict[str, list[list[float]]] = {}
    for row in rows:
        if DECISION_MS in row:
            times.setdefault(row["policy"], []).append(row.pop(DECISION_MS))
    out = {}
    for label, episodes in times.items():
        first = [e[0] for e in episodes]
        later = [d for e in episodes for d in e[1:]]
        total = [sum(e) for e in episodes]
        out[label] = {"first_median_ms": round(float(np.median(first)), 1), "first_max_ms": round(max(first), 1),
                      "episode_median_ms": round(float(np.median(total)), 1), "episode_max_ms": round(max(total), 1),
                      "episodes": len(episodes)}
        if later:  # a policy that decides once per episode has none
            out[label].update(later_median_ms=round(float(np.median(later)), 2),
                              later_p99_ms=round(float(np.percentile(later, 99)), 2), later_max_ms=round(max(later), 2))
    return out


def run_board(entries: Sequence[PolicyEntry], task_sets: dict[str, list[int | None]], workers: int = 1,
              progress: bool = True, built: dict[str, Policy] | None = None,
              variants: dict[str, dict[str, Any]] | None = None) -> PoolOutcome:
    """Run every policy on every task (in every env variant); rows in job order (independent of ``workers``).

    Ctrl-C stops the run (``evaluate.pool``): the outcome holds the episodes that finished and says it
    was interrupted.

    Args:
        entries: the policies.
        task_sets: {"reference": [None], "random": [seeds…]} (either may be absent).
        workers: processes; 1 runs here, in this process.
        progress: show a tqdm bar over episodes.
        built: already-built policies by label, reused when ``workers`` is 1 (saves
            loading a model twice).
        variants: named env settings, {name: env kwargs} (e.g. a payload and a controller model); every
            episode runs in each, and its row says which (``row["variant"]``). Default: the default env.
    """
    variants = variants or {"": {}}
    jobs = make_jobs([e.label for e in entries], task_sets, list(variants))
    if workers <= 1:
        _init_worker(list(entries), single_thread=False, variants=variants)
        _POLICIES.update(built or {})
        return run_serial(jobs, run_job, progress)
    return run_jobs(jobs, run_job, workers, progress, initializer=_init_worker,
                    initargs=(list(entries), True, variants))


def evaluate(entries: Sequence[PolicyEntry], task_sets: dict[str, list[int | None]], workers: int = 1,
             progress: bool = True, built: dict[str, Policy] | None = None,
             variants: dict[str, dict[str, Any]] | None = None) -> list[dict[str, Any]]:
    """:func:`run_board`'s rows; Ctrl-C raises ``KeyboardInterrupt`` once the workers have stopped."""
    outcome = run_board(entries, task_sets, workers, progress, built, variants)
    if outcome.interrupted:
        raise KeyboardInterrupt
    return outcome.rows


# --------------------------------------------------------------------- aggregates
def _median(values: Iterable[float]) -> float | None:
    values = list(values)
    return statistics.median(values) if values else None


def _mean(values: Iterable[float]) -> float | None:
    values = list(values)
    return statistics.fmean(values) if values else None


def aggregate(rows: Sequence[dict[str, Any]], baseline: str = BASELINE,
              limit: str = LIMIT) -> dict[str, dict[str, dict[str, Any]]]:
    """Aggregates per task set and policy: {task: {label: {metric: value}}}.

    Metrics (None where undefined):
        episodes, skipped, successes, success_rate;
        torque_mean, torque_median: ∫Σ|τᵢ|dt [N·m·s] over successful episodes;
        torque_l2_mean, torque_l2_median: ∫‖τ‖₂dt [N·m·s] over successful episodes;
        ratio_of_medians: torque_median / the baseline's torque_median over the same
            (non-skipped) tasks;
        median_task_ratio: median over tasks both solve of torque / baseline torque;
        paired_tasks: how many tasks entered median_task_ratio;
        limit_task_ratio, limit_paired_tasks: the same against the physical limit (the ``limit`` row), where
            the board has one;
        peak_torque_median: median over the episodes that ran of the episode's largest |τᵢ| of any tick [N·m];
        final_hand_error_median_mm, max_hand_error_median_mm: over non-diverged episodes;
        base_attitude_change_abs_mean_deg: mean |Δ base yaw| [deg];
        mean_dme_deviation_mean_deg: mean over episodes of the episode's mean deviation [deg].
    """
    out: dict[str, dict[str, dict[str, Any]]] = {}
    tasks = [t for t in TASK_SETS if any(r["task"] == t for r in rows)]
    for task in tasks:
        task_rows = [r for r in rows if r["task"] == task]
        labels = list(dict.fromkeys(r["policy"] for r in task_rows))
        solved = {label: {r["seed"]: r["episode_torque"] for r in task_rows
                          if r["policy"] == label and r["status"] == "ok" and r["success"]}
                  for label in labels}
        out[task] = {}
        for label in labels:
            mine = [r for r in task_rows if r["policy"] == label]
            ran = [r for r in mine if r["status"] == "ok"]
            good = [r for r in ran if r["success"]]
            torque = [r["episode_torque"] for r in good]
            agg: dict[str, Any] = {
                "episodes": len(ran), "skipped": len(mine) - len(ran), "successes": len(good),
                "success_rate": len(good) / len(ran) if ran else None,
                "torque_mean": _mean(torque), "torque_median": _median(torque),
                "torque_l2_mean": _mean(r["episode_torque_l2"] for r in good),
                "torque_l2_median": _median(r["episode_torque_l2"] for r in good),
                "final_hand_error_median_mm": _median(1e3 * r["final_hand_error"] for r in ran
                                                      if r["final_hand_error"] is not None),
                "max_hand_error_median_mm": _median(1e3 * r["max_hand_error"] for r in ran
                                                    if r["max_hand_error"] is not None),
                "base_attitude_change_abs_mean_deg": _mean(abs(r["base_attitude_change_deg"]) for r in ran
                                                           if r["base_attitude_change_deg"] is not None),
                "mean_dme_deviation_mean_deg": _mean(r["mean_dme_deviation_deg"] for r in ran
                                                     if r["mean_dme_deviation_deg"] is not None),
                "peak_torque_median": _median(r["episode_peak_torque"] for r in ran
                                              if r.get("episode_peak_torque") is not None),
                "ratio_of_medians": None, "median_task_ratio": None, "paired_tasks": 0,
                "limit_task_ratio": None, "limit_paired_tasks": 0,
            }
            attempted = sorted({r["seed"] for r in ran}, key=str)
            if limit in solved:  # against the physical limit, on the tasks both solve (envs.metrics)
                ratios = metrics.paired_ratios(*(metrics.torque_array(solved[k], attempted) for k in (label, limit)))
                agg["limit_task_ratio"] = metrics.median(ratios)
                agg["limit_paired_tasks"] = len(ratios)
            if baseline in solved:
                # Over the tasks this policy ran (skipped tasks excluded); the failed-task rule: envs.metrics.
                mine, base = (metrics.torque_array(solved[k], attempted) for k in (label, baseline))
                agg["ratio_of_medians"] = metrics.ratio_of_medians(mine, base)
                ratios = metrics.paired_ratios(mine, base)
                agg["median_task_ratio"] = metrics.median(ratios)
                agg["paired_tasks"] = len(ratios)
            out[task][label] = agg
    return out


# -------------------------------------------------------------------------- table
_COLUMNS = (
    # (header line 1, header line 2, metric key, format)
    ("policy", "", "label", "s"),
    ("success", "", "success", "s"),
    ("torque mean", "[N·m·s]", "torque_mean", ".2f"),
    ("torque median", "[N·m·s]", "torque_median", ".2f"),
    ("ratio of medians", "med/med_pinv", "ratio_of_medians", ".3f"),
    ("median task ratio", "med(τ/τ_pinv)", "median_task_ratio", ".3f"),
    ("ratio to limit", "med(τ/τ_limit)", "limit_task_ratio", ".3f"),
    ("peak |τ|", "med [N·m]", "peak_torque_median", ".1f"),
    ("∫‖τ‖dt median", "[N·m·s]", "torque_l2_median", ".2f"),
    ("final err med", "[mm]", "final_hand_error_median_mm", ".3f"),
    ("|Δ base att|", "mean [deg]", "base_attitude_change_abs_mean_deg", ".2f"),
    ("DME deviation", "mean [deg]", "mean_dme_deviation_mean_deg", ".2f"),
)

TABLE_NOTE = ("torque = ∫Σ|τᵢ|dt, successful episodes only; ratio of medians = median(τ)/median(τ_pinv) "
              "on the tasks the policy ran;\nmedian task ratio = median over tasks both solve of τ/τ_pinv "
              "(n = paired tasks); ratio to limit = the same against the limit (the least torque within the "
              "success rules, an OCP\nreplayed open loop in MuJoCo: policies.limit); peak |τ| = the episode's "
              "largest |τᵢ| of any 5 ms tick; skipped = task not in the optimal-control or limit cache.")


def format_table(title: str, aggregates: dict[str, dict[str, Any]]) -> str:
    """A fixed-width text table of one task set's aggregates."""
    body = []
    for label, agg in aggregates.items():
        cells = []
        for _, _, key, fmt in _COLUMNS:
            if key == "label":
                cells.append(label)
            elif key == "success":
                skipped = f" ({agg['skipped']} skipped)" if agg["skipped"] else ""
                cells.append(f"{agg['successes']}/{agg['episodes']}{skipped}")
            else:
                value = agg[key]
                text = "–" if value is None or (isinstance(value, float) and math.isnan(value)) else format(value, fmt)
                if key == "median_task_ratio" and value is not None:
                    text += f" (n={agg['paired_tasks']})"
                if key == "limit_task_ratio" and value is not None:
                    text += f" (n={agg['limit_paired_tasks']})"
                cells.append(text)
        body.append(cells)
    head1 = [c[0] for c in _COLUMNS]
    head2 = [c[1] for c in _COLUMNS]
    widths = [max(len(head1[i]), len(head2[i]), *(len(r[i]) for r in body)) for i in range(len(_COLUMNS))]

    def line(cells: list[str]) -> str:
        return "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths))).rstrip()

    rule = "-" * len(line(head1))
    return "\n".join([title, rule, line(head1), line(head2), rule, *(line(r) for r in body), rule])


def format_scoreboard(aggregates: dict[str, dict[str, dict[str, Any]]], task_sets: dict[str, list[int | None]]) -> str:
    """Both task sets' tables and the column note."""
    parts = []
    if "reference" in aggregates:
        parts.append(format_table("Reference task (paper §4: q0 = (15°, −45°, −20°), Δp = (−1.2, 0.7) m)",
                                  aggregates["reference"]))
    if "random" in aggregates:
        seeds = [s for s in task_sets.get("random", []) if s is not None]
        span = f"seeds {min(seeds)}–{max(seeds)}" if seeds else "no seeds"
        if bool(seeds) and all(s in EVALUATION_SEEDS for s in seeds):
            title = "Random held-out tasks"
        elif all(s in VALIDATION_SEEDS for s in seeds):
            title = "Random validation tasks (seeds for tuning, not held out)"
        else:
            title = "Random tasks, not all held out (some are not evaluation seeds)"
        count = f"{len(seeds)} task" + ("" if len(seeds) == 1 else "s")
        parts.append(format_table(f"{title} ({count}, {span})", aggregates["random"]))
    parts.append(TABLE_NOTE)
    return "\n\n".join(parts)


# -------------------------------------------------------------------------- files
CSV_COLUMNS = ("policy", "spec", "task", "seed", "status", "success", "diverged", "episode_torque",
               "episode_torque_l2", "episode_peak_torque", "final_hand_error", "max_hand_error", "base_attitude_change",
               "base_attitude_change_deg", "mean_dme_deviation", "mean_dme_deviation_deg", "steps",
               "clipped_actions", "q0_1", "q0_2", "q0_3", "q_end_1", "q_end_2", "q_end_3", "start_x", "start_y", "target_x", "target_y", "reason")


def write_csv(path: str, rows: Sequence[dict[str, Any]], columns: Sequence[str] = CSV_COLUMNS) -> None:
    """One line per episode; empty cells for undefined values (radians, metres, N·m·s)."""
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(columns), extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: ("" if row.get(k) is None else repr(row[k]) if isinstance(row.get(k), float)
                                 else row.get(k, "")) for k in columns})
