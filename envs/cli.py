"""argparse pieces shared by every command line of the project: one-line errors (exit status 2), help that
shows defaults, and ``k:v`` pairs (rl-zoo3's ``--env-kwargs`` style)."""

from __future__ import annotations

import argparse
import ast
from typing import Any, NoReturn, Sequence


class DefaultsFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows every default; an option whose default depends on others says so in its own help."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        return action.help if action.default is None else super()._get_help_string(action)


class OneLineParser(argparse.ArgumentParser):
    """argparse with the project's one-line errors: ``prog: error: …`` on stderr, exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def parse_args(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> argparse.Namespace | int:
    """``parser``'s arguments, or the exit status where argparse has already answered (its one-line error:
    2, or ``--help``: 0), for a command line's ``main`` to return."""
    try:
        return parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)


def refuse(prog: str, message: str) -> int:
    """Print the one-line error (``prog: error: message``) on stderr; returns exit status 2, for a
    command line's ``main`` to return after argparse is done (bad values found later, missing files)."""
    import sys

    print(f"{prog}: error: {message}", file=sys.stderr)
    return 2


def parse_value(text: str) -> Any:
    """'3' → 3, '0.5' → 0.5, 'true' → True, '[1, 2]' → [1, 2], anything else stays a string."""
    lowered = text.strip().lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    if lowered in ("none", "null"):
        return None
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


class KeyValueAction(argparse.Action):
    """Collect ``k:v`` pairs into a dict, as rl-zoo3's ``--env-kwargs`` does."""

    def __call__(self, parser, namespace, values, option_string=None):
        out = dict(getattr(namespace, self.dest) or {})
        for item in values:
            key, sep, value = item.partition(":")
            if not sep or not key:
                parser.error(f"{option_string} expects key:value pairs, got {item!r}")
            out[key] = parse_value(value)
        setattr(namespace, self.dest, out)


def single_threaded() -> None:
    """One CPU thread for torch and the BLAS/OpenMP libraries in this process (every command line calls it).

    The project's networks are small (256×256 MLPs) and its batches modest: on a 2-core machine, torch's
    intra-op threads make a 256×256 layer's batch-1 forward 70× and a batch-2560 forward and backward 10×
    slower than one thread (``evaluate.benchmark``'s machine notes). Work is spread over processes instead
    (``--workers``). A value the user set in the environment is kept.
    """
    import os
    import sys

    for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(name, "1")
    if "torch" in sys.modules:
        import torch

        torch.set_num_threads(int(os.environ["OMP_NUM_THREADS"]))


def check_workers_and_out(workers: int, out: str) -> None:
    """A board command's ``--workers`` (at least 1) and ``--out`` (created here).

    Raises:
        ValueError: naming the option, for too few workers or a folder that cannot be created.
    """
    import os

    if workers < 1:
        raise ValueError("--workers must be at least 1")
    try:
        os.makedirs(out, exist_ok=True)
    except OSError as err:
        raise ValueError(f"cannot create --out {out!r}: {err.strerror or err}") from None
