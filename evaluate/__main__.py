"""``python -m evaluate``: one scoreboard for every policy, and the paper's figures.

With no arguments it is the README's main job: pinv, dme, dme-gradient, rns, optimal (from
its cache) and the shipped PPO model (skipped with a warning while it does not exist)
on the reference task and 20 held-out random tasks (seeds 1000–1019), the table on
stdout, ``results.json``/``results.csv``/``scoreboard.txt``, the figures and a GIF in
``results/``.

Examples::

    python -m evaluate --policy pinv --policy dme --task random --episodes 5 --out /tmp/ev
    python -m evaluate --policy ppo:runs/ppo_seed0 --workers 2 --no-figures
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import os
import platform
import re
import subprocess
import sys
import time
from importlib import metadata
from typing import Any, Sequence

from evaluate import scoreboard
from evaluate.rollout import PolicySpecError, load_policy, make_env, run_episode
from evaluate.scoreboard import BASELINE, PolicyEntry
from policies import LearnedPolicy, OptimalControl, Policy
from policies.learned import DEFAULT_MODEL_DIR, MODEL_FILE

PROG = "python -m evaluate"
PACKAGE = "space-manipulator-rl"
DEFAULT_POLICIES = ("pinv", "dme", "dme-gradient", "rns", "optimal", "ppo")
DEFAULT_SEED = 1000
DEFAULT_EPISODES = 20
VERSIONED = ("numpy", "mujoco", "gymnasium", "stable-baselines3", "torch", "scipy", "matplotlib")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG, description="Score policies of SpaceManipulator-v0 on the reference task and held-out random "
                               "tasks; write results.json/.csv and the paper's figures.")
    parser.add_argument("--policy", action="append", metavar="SPEC", default=None,
                        help="pinv | dme | dme-gradient | rns | optimal[:CACHE] | ppo[:PATH]; repeatable "
                             f"(default: {', '.join(DEFAULT_POLICIES)}; ppo skipped if not shipped yet). "
                             f"{BASELINE} is added as the ratio baseline if missing.")
    parser.add_argument("--task", choices=("reference", "random", "both"), default="both",
                        help="task set(s) to score (default: both)")
    parser.add_argument("--episodes", type=_non_negative, default=DEFAULT_EPISODES,
                        help=f"random tasks (default {DEFAULT_EPISODES})")
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED,
                        help=f"first random-task seed; tasks are seeds S..S+N-1 (default {DEFAULT_SEED})")
    parser.add_argument("--out", default="results", metavar="DIR", help="output folder (default results/)")
    parser.add_argument("--workers", type=_positive, default=1,
                        help="worker processes, each with its own env (default 1)")
    parser.add_argument("--figures", action=argparse.BooleanOptionalAction, default=True,
                        help="draw the figures (default: on)")
    parser.add_argument("--figure-task", default="reference", metavar="reference|SEED",
                        help="task of the figures: 'reference' or a random-task seed (default reference)")
    parser.add_argument("--gif", action=argparse.BooleanOptionalAction, default=None,
                        help="render an animated GIF of one episode (default: on only with no --policy)")
    parser.add_argument("--gif-policy", metavar="SPEC", default=None,
                        help="policy of the GIF (default: dme if scored, else the first policy)")
    parser.add_argument("--solve-missing", action="store_true",
                        help="let 'optimal' solve tasks missing from its cache (minutes per task); "
                             "otherwise they are skipped")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _non_negative(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be non-negative, got {value}")
    return value


def _warn(message: str) -> None:
    print(f"{PROG}: warning: {message}", file=sys.stderr)


def _fail(message: str) -> int:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    return 2


def _label(spec: str) -> str:
    name, _, path = spec.partition(":")
    name = name.strip().lower()
    if not path:
        return name
    return f"{name}:{os.path.basename(os.path.normpath(path)) or path}"


def resolve_policies(specs: Sequence[str], solve_missing: bool
                     ) -> tuple[list[PolicyEntry], list[dict[str, Any]], dict[str, Policy]]:
    """Validate every spec by building it once; entries, their metadata and the built policies.

    Raises:
        PolicySpecError: unknown name, missing or corrupt model.
    """
    entries: list[PolicyEntry] = []
    meta: list[dict[str, Any]] = []
    built: dict[str, Policy] = {}
    for spec in dict.fromkeys(s.strip() for s in specs):
        name = spec.partition(":")[0].strip().lower()
        kwargs: dict[str, Any] = {"solve_missing": solve_missing} if name == "optimal" else {}
        policy = load_policy(spec, **kwargs)
        label = _label(spec)
        while label in built:
            label += "'"
        built[label] = policy
        model_path = None
        info: dict[str, Any] = {"label": label, "spec": spec, "class": type(policy).__name__, "kwargs": kwargs}
        if isinstance(policy, LearnedPolicy):
            model_path = policy.path
            info["training_meta"] = policy.meta
        elif isinstance(policy, OptimalControl):
            model_path = os.path.abspath(policy.cache_path)
            info["cache_exists"] = os.path.isfile(model_path)
        info["model_path"] = model_path
        entries.append(PolicyEntry(spec=spec, label=label, kwargs=kwargs, model_path=model_path))
        meta.append(info)
    return entries, meta, built


def _package_version() -> str:
    try:
        return metadata.version(PACKAGE)
    except metadata.PackageNotFoundError:
        pass
    try:  # a source checkout that was never pip-installed
        import tomllib

        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        with open(os.path.join(root, "pyproject.toml"), "rb") as f:
            return f"{tomllib.load(f)['project']['version']} (source tree, not installed)"
    except Exception:
        return "unknown"


def _git_commit() -> str | None:
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    if head.returncode != 0:
        return None
    return head.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")


def _versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {PACKAGE: _package_version(), "python": platform.python_version()}
    for name in VERSIONED:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def _env_settings(task: str) -> dict[str, Any]:
    env = make_env(task)
    base = env.unwrapped
    settings = {"id": env.spec.id if env.spec else None, "kwargs": {"task": task},
                "duration": base.duration, "agent_dt": base.agent_dt, "control_dt": base.control_dt,
                "nu_max": base.nu_max, "k_e": base.k_e, "k_p": base.k_p, "k_v": base.k_v,
                "reach_margin": base.reach_margin, "divergence_error": base.divergence_error,
                "success_final_error": base.success_final_error, "success_max_error": base.success_max_error,
                "timestep": float(base.model.opt.timestep)}
    env.close()
    return settings


def _json_safe(value: Any) -> Any:
    """NaN/inf → None (strict JSON); numpy scalars and arrays → Python."""
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if hasattr(value, "tolist"):
        return _json_safe(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _figure_task(text: str) -> tuple[str, int | None]:
    if text.strip().lower() == "reference":
        return "reference", None
    try:
        return "random", int(text)
    except ValueError:
        raise PolicySpecError(f"--figure-task must be 'reference' or an integer seed, got {text!r}") from None


def _figure_rollouts(policies: dict[str, Policy], task: str, seed: int | None) -> dict[str, Any]:
    """Recorded episodes {label: EpisodeResult} on the figure task (optimal skipped if not cached)."""
    env = make_env(task)
    results = {}
    try:
        for label, policy in policies.items():
            try:
                results[label] = run_episode(policy, env, seed=seed, record=True)
            except KeyError as err:
                _warn(f"figures: {label} skipped ({str(err).strip(chr(39))})")
    finally:
        env.close()
    return results


def _safe_name(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", label).strip("_") or "policy"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m evaluate`` / ``space-manipulator-evaluate``; the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse already printed usage and the error (or --help)
        return int(exc.code or 0)
    started = time.perf_counter()

    specs = list(args.policy or DEFAULT_POLICIES)
    if args.policy is None and not os.path.isfile(os.path.join(DEFAULT_MODEL_DIR, MODEL_FILE)):
        _warn(f"no shipped PPO model at {DEFAULT_MODEL_DIR}; scoring without ppo")
        specs.remove("ppo")
    try:
        figure_task = _figure_task(args.figure_task)
        names = [s.partition(":")[0].strip().lower() for s in specs]
        add_baseline = BASELINE not in names
        entries, policy_meta, built = resolve_policies([BASELINE] * add_baseline + specs, args.solve_missing)
    except PolicySpecError as err:
        return _fail(str(err))
    if add_baseline:
        _warn(f"added {BASELINE} as the baseline of the torque ratios")
    make_gif = args.policy is None if args.gif is None else args.gif
    gif_entry = None
    if make_gif:
        wanted = _label(args.gif_policy) if args.gif_policy else ("dme" if any(e.label == "dme" for e in entries)
                                                                 else entries[0].label)
        gif_entry = next((e for e in entries if e.label == wanted), None)
        if gif_entry is None:
            return _fail(f"--gif-policy {args.gif_policy!r} is not among the scored policies "
                         f"({', '.join(e.label for e in entries)})")

    task_sets: dict[str, list[int | None]] = {}
    if args.task in ("reference", "both"):
        task_sets["reference"] = [None]
    if args.task in ("random", "both"):
        task_sets["random"] = list(range(args.seed, args.seed + args.episodes))
    os.makedirs(args.out, exist_ok=True)

    rows = scoreboard.evaluate(entries, task_sets, workers=args.workers, progress=not args.quiet, built=built)
    for label in dict.fromkeys(r["policy"] for r in rows):
        skipped = [r for r in rows if r["policy"] == label and r["status"] == "skipped"]
        if skipped:
            _warn(f"{label}: {len(skipped)} of {sum(r['policy'] == label for r in rows)} tasks skipped "
                  f"(not in the optimal-control cache; --solve-missing solves them)")
    aggregates = scoreboard.aggregate(rows)
    table = scoreboard.format_scoreboard(aggregates, task_sets)
    print(table)
    eval_seconds = time.perf_counter() - started

    outputs: dict[str, Any] = {"figures": {}, "gif": None}
    if args.figures:
        from evaluate.figures import make_figures  # matplotlib only when drawing

        recorded = _figure_rollouts(built, *figure_task)
        outputs["figures"] = {k: os.path.basename(p) for k, p in make_figures(recorded, args.out).items()}
    if gif_entry is not None:
        from evaluate.animation import write_gif

        gif_path = os.path.join(args.out, f"episode_{_safe_name(gif_entry.label)}.gif")
        try:
            write_gif(built[gif_entry.label], gif_path, task=figure_task[0], seed=figure_task[1])
            outputs["gif"] = {"file": os.path.basename(gif_path), "policy": gif_entry.label,
                              "task": figure_task[0], "seed": figure_task[1]}
        except KeyError as err:
            _warn(f"gif skipped: {err}")

    report = {
        "metadata": {
            "timestamp": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
            "versions": _versions(), "git_commit": _git_commit(), "platform": platform.platform(),
            "argv": list(sys.argv[1:] if argv is None else argv),
            "seeds": task_sets, "env": {task: _env_settings(task) for task in task_sets},
            "workers": args.workers, "baseline": BASELINE,
            "figure_task": {"task": figure_task[0], "seed": figure_task[1]},
            "evaluation_seconds": round(eval_seconds, 2),
            "definitions": {"episode_torque": "∫Σ|τᵢ|dt [N·m·s]", "episode_torque_l2": "∫‖τ‖₂dt [N·m·s]",
                            "torque aggregates": "successful episodes only",
                            "ratio_of_medians": "median(τ) / median(τ_pinv), pinv on the tasks the policy ran",
                            "median_task_ratio": "median over tasks both solve of τ/τ_pinv",
                            "angles": "rad unless the key ends in _deg", "lengths": "m unless the key ends in _mm"},
        },
        "policies": policy_meta,
        "aggregates": aggregates,
        "episodes": rows,
        "outputs": outputs,
    }
    with open(os.path.join(args.out, "results.json"), "w") as f:
        json.dump(_json_safe(report), f, indent=1, allow_nan=False, ensure_ascii=False)
    scoreboard.write_csv(os.path.join(args.out, "results.csv"), rows)
    with open(os.path.join(args.out, "scoreboard.txt"), "w") as f:
        f.write(table + "\n")
    written = ["results.json", "results.csv", "scoreboard.txt", *outputs["figures"].values()]
    if outputs["gif"]:
        written.append(outputs["gif"]["file"])
    print(f"\nwrote {', '.join(written)} to {os.path.abspath(args.out)} "
          f"({time.perf_counter() - started:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
