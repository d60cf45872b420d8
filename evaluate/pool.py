"""Episodes on worker processes that stop when asked: a bounded queue, Ctrl-C, and a word while they start.

:func:`run_jobs` keeps at most ``2 × workers`` jobs submitted at a time, so that Ctrl-C (SIGINT) has
only the episodes in flight to wait for: it stops submitting, cancels what is queued, waits up to
:data:`DRAIN_SECONDS` for the episodes in flight and returns what finished with ``interrupted`` set.
A second Ctrl-C ends the workers at once. The workers ignore SIGINT themselves (the terminal sends
it to the whole process group), so an episode is never cut in half and the parent decides.
"""

from __future__ import annotations

import signal
import sys
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from multiprocessing import get_context
from typing import Any, Callable, Sequence

from tqdm import tqdm

#: Seconds the parent waits for the episodes in flight after Ctrl-C before it ends the workers.
DRAIN_SECONDS = 10.0
#: Seconds without a finished episode after which the parent says what the workers are doing.
FIRST_RESULT_NOTICE_SECONDS = 10.0


@dataclass
class PoolOutcome:
    """What :func:`run_jobs` returns: the rows of the jobs that finished, in job order, and whether
    Ctrl-C stopped the run before every job ran."""

    rows: list[dict[str, Any]] = field(default_factory=list)
    interrupted: bool = False
    total: int = 0


def _ignore_sigint_then(initializer: Callable[..., None] | None, *initargs: Any) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if initializer is not None:
        initializer(*initargs)


def run_serial(jobs: Sequence[Any], run: Callable[[Any], dict[str, Any]], progress: bool) -> PoolOutcome:
    """Every job in this process; Ctrl-C stops after the episode it cuts short (that one is not kept)."""
    outcome = PoolOutcome(total=len(jobs))
    with tqdm(total=len(jobs), desc="episodes", unit="ep", disable=not progress, dynamic_ncols=True) as bar:
        try:
            for job in jobs:
                outcome.rows.append(run(job))
                bar.update()
        except KeyboardInterrupt:
            outcome.interrupted = True
    return outcome


def run_jobs(jobs: Sequence[Any], run: Callable[[Any], dict[str, Any]], workers: int, progress: bool = True,
             initializer: Callable[..., None] | None = None, initargs: tuple[Any, ...] = ()) -> PoolOutcome:
    """Run ``run(job)`` for every job on ``workers`` spawned processes; rows sorted by their ``index``.

    Args:
        jobs: picklable jobs.
        run: a module-level function of one job, returning a row with an ``index`` key.
        workers: processes (each initialized with ``initializer(*initargs)``).
        progress: a tqdm bar over the jobs.
    """
    outcome = PoolOutcome(total=len(jobs))
    pending = list(reversed(jobs))
    in_flight: set[Future] = set()
    started = time.perf_counter()
    noticed = False
    # spawn: a clean interpreter per worker (no forked MuJoCo/torch/GL state).
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"),
                               initializer=_ignore_sigint_then, initargs=(initializer, *initargs))
    bar = tqdm(total=len(jobs), desc="episodes", unit="ep", disable=not progress, dynamic_ncols=True)
    try:
        while pending or in_flight:
            while pending and len(in_flight) < 2 * workers:
                in_flight.add(pool.submit(run, pending.pop()))
            done, in_flight = wait(in_flight, timeout=FIRST_RESULT_NOTICE_SECONDS, return_when=FIRST_COMPLETED)
            if not done and not outcome.rows and not noticed:
                noticed = True
                print(f"no episode has finished in {time.perf_counter() - started:.0f} s: the workers are starting "
                      "(the first run on a machine compiles the kernel, about a minute; later runs load it)",
                      file=sys.stderr, flush=True)
            for future in done:
                outcome.rows.append(future.result())
                bar.update()
    except KeyboardInterrupt:
        outcome.interrupted = True
        bar.close()
        print(f"\ninterrupted: waiting up to {DRAIN_SECONDS:.0f} s for the {len(in_flight)} episodes in flight "
              "(Ctrl-C again to stop at once)", file=sys.stderr, flush=True)
        try:
            done, _ = wait(in_flight, timeout=DRAIN_SECONDS)
            outcome.rows.extend(f.result() for f in done if not f.cancelled() and f.exception() is None)
        except KeyboardInterrupt:
            pass
    finally:
        bar.close()
        if outcome.interrupted:
            for process in list(getattr(pool, "_processes", {}).values()):  # what is left of the episodes in flight
                process.terminate()
        pool.shutdown(wait=not outcome.interrupted, cancel_futures=True)
    outcome.rows.sort(key=lambda row: row["index"])
    return outcome
