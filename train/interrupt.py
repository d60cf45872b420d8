"""Ctrl-C during training: stop at the next env step, save, and exit 130 without a traceback.

A terminal's Ctrl-C sends SIGINT to the whole foreground process group: the main process,
the SubprocVecEnv workers (which ignore it, see ``train.environments.make_base_env``) and
any ``| tee`` (which dies, so later writes to stdout or stderr fail with a broken pipe).
"""

from __future__ import annotations

import os
import signal
import sys
from types import FrameType
from typing import TextIO

from stable_baselines3.common.callbacks import BaseCallback


class GracefulInterrupt:
    """Context manager: the first SIGINT sets :attr:`requested`; a second one raises KeyboardInterrupt.

    Outside the main thread (where signal handlers cannot be set) it does nothing.
    """

    def __init__(self) -> None:
        self.requested = False
        self._previous = None

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        say("\nInterrupted: stopping at the next env step and saving (Ctrl-C again to stop at once)", sys.stderr)

    def __enter__(self) -> GracefulInterrupt:
        try:
            self._previous = signal.signal(signal.SIGINT, self._handle)
        except ValueError:  # not the main thread
            self._previous = None
        return self

    def __exit__(self, *exc: object) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)


class StopOnInterrupt(BaseCallback):
    """Ends ``model.learn`` at the next env step once ``interrupt.requested`` is set."""

    def __init__(self, interrupt: GracefulInterrupt) -> None:
        super().__init__()
        self.interrupt = interrupt

    def _on_step(self) -> bool:
        return not self.interrupt.requested


def silence(stream: TextIO) -> None:
    """Point a stream whose reader has gone (a broken pipe) at /dev/null, so later writes and
    the interpreter's final flush succeed."""
    try:
        fd = stream.fileno()
    except (OSError, ValueError):
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, fd)
    os.close(devnull)


def say(message: str, stream: TextIO | None = None) -> None:
    """print() that survives a closed pipe (e.g. ``| tee`` killed by the same Ctrl-C)."""
    stream = stream or sys.stdout
    try:
        print(message, file=stream, flush=True)
    except (BrokenPipeError, OSError):
        silence(stream)


def flush_quietly() -> None:
    """Flush stdout and stderr, silencing whichever pipe is broken."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (BrokenPipeError, OSError):
            silence(stream)
