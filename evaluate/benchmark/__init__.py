"""Throughput and latency benchmarks, each figure a ratio against an anchor measured in the same run.

    python -m evaluate.benchmark                        # a few minutes
    python -m evaluate.benchmark --quick                # fewer repeats (seconds per figure)
    python -m evaluate.benchmark --solver               # adds the solver's rows on 2 workers (about 2 min)
    python -m evaluate.benchmark --solver --json results/benchmark.json   # the committed figures

Everything runs in one process pinned to one core (``os.sched_setaffinity``, where the platform
has it) with one BLAS/OpenMP thread, so figures from different runs compare. On a shared machine
absolute numbers still move with the load; the ratios move less, since numerator and anchor see
the same machine a few seconds apart: throughputs are the best of several interleaved repeats (the
least disturbed one), latencies the median of many single calls.

Each figure's anchor is stated beside its measurement, in ``evaluate.benchmark.measurements.MEASUREMENTS``.

The PPO and solver figures need more than one core to show a speed-up: for them (only) the
affinity is widened to at most two of the cores the process started with.

One module a job: :mod:`.timing` (the timed functions), :mod:`.measurements` (the table of named
measurements: adding a figure is one entry of ``MEASUREMENTS``), :mod:`.cli` (the command line and the
markdown table).
"""

from __future__ import annotations

import os

# Before numpy / torch load: one thread each, so one core means one core.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("MUJOCO_GL", "osmesa")

from evaluate.benchmark.cli import main, markdown_table  # noqa: E402
from evaluate.benchmark.measurements import MEASUREMENTS, Figure, run  # noqa: E402

__all__ = ["MEASUREMENTS", "Figure", "main", "markdown_table", "run"]
