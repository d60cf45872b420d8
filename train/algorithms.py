"""The SB3 algorithms ``python -m train`` trains, and what a config may pass them (read from their signatures).

SB3 is imported when a class or its signature is asked for, so that a config's other settings are
checked without it.
"""

from __future__ import annotations

import inspect
from typing import Any

#: The SB3 algorithms ``python -m train`` trains (``AlgoConfig.name``).
ALGOS = ("ppo", "sac")
#: Algorithm arguments that ``python -m train`` sets itself (from the run settings and flags).
ALGO_RESERVED = ("self", "env", "seed", "verbose", "device", "tensorboard_log", "_init_setup_model")


def algorithm_class(name: str) -> type:
    """The SB3 class of :data:`ALGOS` ``name``."""
    import stable_baselines3

    return getattr(stable_baselines3, name.upper())


def algo_parameters(name: str) -> list[str]:
    """The keyword arguments a config may give the algorithm ``name`` (SB3's, minus what the run sets)."""
    if name not in ALGOS:
        return []
    return [p for p in inspect.signature(algorithm_class(name).__init__).parameters if p not in ALGO_RESERVED]


def check_algo_keys(name: str, kwargs: dict[str, Any]) -> None:
    """Refuse unknown algorithm arguments, and text where the algorithm's default is a number."""
    unknown = sorted(set(kwargs) - set(algo_parameters(name)))
    if unknown:
        raise ValueError(f"unknown {name.upper()} hyperparameter(s) {', '.join(map(repr, unknown))}")
    check_numbers(algorithm_class(name).__init__, kwargs, f"{name.upper()} hyperparameter")


def check_numbers(function: Any, kwargs: dict[str, Any], what: str) -> None:
    """ValueError for a keyword argument of ``function`` whose default is a number but whose value is not."""
    parameters = inspect.signature(function).parameters
    for key, value in kwargs.items():
        default = parameters[key].default if key in parameters else None
        if isinstance(default, (int, float)) and not isinstance(default, bool) and (
                isinstance(value, bool) or not isinstance(value, (int, float))):
            raise ValueError(f"{what} {key} must be a number, got {value!r}")
