"""The names ``make_policy`` accepts, what each is, and spec checks: pure Python, cheap to import,
so command lines can refuse a bad ``--policy`` before loading MuJoCo, numba or torch."""

from __future__ import annotations

import os

#: The policy every torque ratio on the scoreboard is relative to.
BASELINE = "pinv"
#: The policy every ratio to the physical limit is relative to (the least torque within the success rules).
LIMIT = "limit"
#: A trained agent's folder holds its SB3 model in this file (``policies.learned``).
MODEL_FILE = "model.zip"
#: The shipped agent (``ppo`` with no path) and its model file.
SHIPPED_MODEL_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "pretrained", "ppo")
SHIPPED_MODEL = os.path.join(SHIPPED_MODEL_DIR, MODEL_FILE)
#: The shipped agent of reinforcement learning alone, from scratch (``ppo-scratch``; PPO or SAC).
SCRATCH_MODEL_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "pretrained", "ppo-scratch")
SCRATCH_MODEL = os.path.join(SCRATCH_MODEL_DIR, MODEL_FILE)
#: The shipped agent of the ``path`` action mode (``ppo-path``): cloned from the path mode's optima, with DAgger.
PATH_MODEL_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "pretrained", "ppo-path")
PATH_MODEL = os.path.join(PATH_MODEL_DIR, MODEL_FILE)

#: name → (its options after ':' or "", what it is). The one list of policies: ``make_policy``,
#: the command lines' ``--policy`` help and their refusals read it.
POLICIES: dict[str, tuple[str, str]] = {
    "pinv": ("", "the pseudo-inverse: zero null-space action (norm minimization)"),
    "dme": ("", "the paper's DME task-priority law (eqs. 20-23)"),
    "dme-hold": ("", "eq. 22's compensation term alone (the axis held, no turn toward the motion)"),
    "dme-gradient": ("", "gradient projection on the torque per unit hand acceleration along the motion"),
    "rns": ("", "reaction null space: null motion that stops the base rotating"),
    "optimal": ("CACHE", "the off-line optimum per task, replayed from a cache (default: the shipped one)"),
    "ppo": ("PATH", "a trained SB3 model (default: the shipped agent)"),
    "ppo-checked": ("PATH", "a trained model checked on the twin against pinv and rns at the episode's start"),
    "ppo-scratch": ("", "the shipped agent of reinforcement learning alone, from scratch (no imitation)"),
    "ppo-path": ("", "the shipped agent of action_mode=\"path\": cloned from the path mode's optima, with DAgger"),
    "ppo-path-checked": ("", "ppo-path checked on the twin against pinv and rns at the episode's start"),
    "mpc": ("K=V,...", "receding-horizon control on the twin (options: policies.mpc.MPCConfig)"),
    "mpc-path": ("K=V,...", "mpc in action_mode=\"path\": it also plans a bounded correction of the hand's reference "
                 "inside the success tube (options: policies.mpc.MPCConfig)"),
    "limit": ("PROBLEM", "the physical limit per task: its OCP torques replayed open loop in the env's torque mode "
              "(problems: policies.limit.cache; default tube, at the env's torque limit)"),
}
POLICY_NAMES = tuple(POLICIES)


def spec_forms() -> str:
    """``pinv | dme | … | optimal[:CACHE] | ppo[:PATH] | …``: every accepted form, for help texts."""
    return " | ".join(f"{name}[:{options}]" if options else name for name, (options, _) in POLICIES.items())


def check_spec(spec: str) -> tuple[str, str]:
    """(name, options) of a policy spec ``NAME[:OPTIONS]``.

    Raises:
        ValueError: for an unknown name, or options given to a policy that takes none.
    """
    name, _, options = str(spec).partition(":")
    name = name.strip().lower()
    if name not in POLICIES:
        raise ValueError(f"unknown policy {spec!r}; choose from {spec_forms()}")
    if options and not POLICIES[name][0]:
        raise ValueError(f"policy {name!r} takes no options (got {spec!r})")
    return name, options
