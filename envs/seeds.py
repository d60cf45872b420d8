"""What each task seed is for, and seed lists on the command line (pure Python: cheap to import).

A random task is ``reset(seed=s)`` of ``task="random"``; the ranges below never overlap.
"""

from __future__ import annotations

#: Tuning, validation and checkpoint selection.
VALIDATION_SEEDS = range(0, 1000)
#: Evaluation only: never train, tune or pick checkpoints on these.
EVALUATION_SEEDS = range(1000, 10_000)
#: The scoreboard's tasks (a prefix of the evaluation seeds), besides the reference task.
SCOREBOARD_SEEDS = range(1000, 1100)
#: Training data uses seeds from here up.
TRAINING_SEED_START = 10_000


def parse_seeds(text: str) -> list[int]:
    """'1000-1019', '1,2,5' or '3, 10-12' → list of ints ('' → []).

    Raises:
        ValueError: for a malformed part, a negative seed or an empty range such as '9-3'.
    """
    seeds: list[int] = []
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        lo, sep, hi = part.partition("-")
        try:
            first, last = (int(lo), int(hi)) if sep else (int(part), int(part))
        except ValueError:
            raise ValueError(f"bad seed list {text!r}: {part!r} is not a seed or a range A-B of seeds") from None
        if first < 0:
            raise ValueError(f"bad seed list {text!r}: seeds are non-negative")
        if last < first:
            raise ValueError(f"bad seed list {text!r}: empty range {part!r}")
        seeds.extend(range(first, last + 1))
    return seeds


def require_not_evaluation(seeds, what: str = "seeds") -> None:
    """Raise ``ValueError`` if any seed is an evaluation seed (1000–9999)."""
    bad = sorted({int(s) for s in seeds if int(s) in EVALUATION_SEEDS})
    if bad:
        shown = ", ".join(map(str, bad[:5])) + (", …" if len(bad) > 5 else "")
        raise ValueError(f"{what} must not be evaluation seeds ({EVALUATION_SEEDS.start}–{EVALUATION_SEEDS.stop - 1}); "
                         f"got {shown}")


def parse_evaluation_seeds(text: str, what: str = "--seeds") -> list[int]:
    """:func:`parse_seeds` of a board's task seeds, which must be evaluation seeds (1000–9999).

    Raises:
        ValueError: for a malformed list, or a seed outside the evaluation range.
    """
    seeds = parse_seeds(text)
    if any(s not in EVALUATION_SEEDS for s in seeds):
        raise ValueError(f"{what} must be evaluation seeds ({EVALUATION_SEEDS.start}–{EVALUATION_SEEDS.stop - 1})")
    return seeds
