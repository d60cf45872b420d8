"""``python -m evaluate``: one scoreboard for every policy, and the paper's figures.

With no arguments it is the README's main job: every policy of ``DEFAULT_POLICIES`` (pinv,
the DME laws, rns, optimal from its cache, the shipped agent pure and checked, the shipped
from-scratch agent, mpc, mpc-path in the ``path`` action mode, and the physical limit from its
cache; a shipped agent that is missing is skipped with a warning) on the reference task and the
100 held-out random tasks of the scoreboard (seeds 1000–1099), the table on
stdout, ``results.json``/``results.csv``/``scoreboard.txt``, the figures and a GIF in ``results/``.

The results are written first, then the figures and the GIF; a rendering failure costs
only the GIF (one warning line). Everything written but ``run_metadata.json`` depends only
on the tree and the installed packages, so a rerun on an unchanged tree rewrites the same
bytes; ``run_metadata.json`` (time, commit, platform, arguments, timings) is not committed.

Examples::

    python -m evaluate --policy pinv --policy dme --task random --episodes 5 --out /tmp/ev
    python -m evaluate --policy ppo:runs/ppo_seed0 --workers 2 --no-figures
    python -m evaluate --policy pinv --policy rns --seeds 0-9 --task random --no-figures --out /tmp/val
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
import warnings
from importlib import metadata
from typing import TYPE_CHECKING, Any, Sequence

from envs.cli import DefaultsFormatter, OneLineParser, parse_args, refuse, single_threaded
from envs.seeds import EVALUATION_SEEDS, SCOREBOARD_SEEDS, parse_seeds
from policies.registry import BASELINE, PATH_MODEL, SCRATCH_MODEL, SHIPPED_MODEL, check_spec, spec_forms

if TYPE_CHECKING:  # the heavy modules load after the arguments are checked (a refusal costs no MuJoCo)
    from evaluate.scoreboard import PolicyEntry
    from policies import Policy

PROG = "python -m evaluate"
DEFAULT_POLICIES = ("pinv", "dme", "dme-hold", "dme-gradient", "rns", "optimal", "ppo", "ppo-checked", "ppo-scratch",
                    "ppo-path", "ppo-path-checked", "mpc", "mpc-path", "limit")
DEFAULT_SEED = SCOREBOARD_SEEDS.start
DEFAULT_EPISODES = len(SCOREBOARD_SEEDS)
RUN_METADATA = "run_metadata.json"  # not committed (.gitignore): what differs between two runs of one tree
VERSIONED = ("numpy", "mujoco", "gymnasium", "stable-baselines3", "torch", "scipy", "matplotlib", "imageio")
MAIN_OUT = "results"
RUNS_OUT = os.path.join("runs", "evaluate")
#: Rough seconds of one episode on one core, by policy (the rest: :data:`TYPICAL_SECONDS`), for the
#: estimate a long run prints before it starts.
EPISODE_SECONDS = {"mpc": 1.5, "mpc-path": 2.0, "ppo-checked": 0.1, "ppo-path-checked": 0.2}
TYPICAL_SECONDS = 0.05
#: A run whose estimate passes this many seconds says how many episodes and how long before it starts.
LONG_RUN_SECONDS = 300.0
RENDER_FIX = ("headless rendering needs MUJOCO_GL=egl (with libegl1), or MUJOCO_GL=osmesa with Debian's "
              "libosmesa6")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog=PROG, formatter_class=DefaultsFormatter,
        description="Score policies of SpaceManipulator-v0 on the reference task and held-out random tasks; "
                    "write results.json/.csv/scoreboard.txt, then the paper's figures and a GIF.")
    parser.add_argument("--policy", action="append", metavar="SPEC", default=None,
                        help=f"{spec_forms()}; repeatable; {BASELINE} is added as the ratio baseline if "
                             f"missing (default: {', '.join(DEFAULT_POLICIES)}; ppo, ppo-checked, "
                             "ppo-scratch, ppo-path and ppo-path-checked skipped while their agent is not shipped)")
    parser.add_argument("--task", choices=("reference", "random", "both"), default="both",
                        help="task set(s) to score")
    parser.add_argument("--episodes", type=_non_negative, default=None,
                        help=f"random tasks, seeds S..S+N-1 (default: {DEFAULT_EPISODES})")
    parser.add_argument("--seed", type=int, default=None,
                        help=f"first random-task seed S; evaluation seeds are {EVALUATION_SEEDS.start}–"
                             f"{EVALUATION_SEEDS.stop - 1} (default: {DEFAULT_SEED})")
    parser.add_argument("--seeds", metavar="LIST", default=None,
                        help="random-task seeds as a list, e.g. '1000-1019' or '1000,1005,1010-1012' "
                             "(instead of --seed/--episodes; default: the --seed/--episodes range)")
    parser.add_argument("--out", default=None, metavar="DIR",
                        help=f"output folder (default: {MAIN_OUT}/ for the main job, the command with no task, "
                             f"seed or policy options; {RUNS_OUT}/<UTC time>/ for any other run, so that a small "
                             "run never overwrites the committed board)")
    parser.add_argument("--workers", type=_positive, default=2, help="worker processes, each with its own env")
    parser.add_argument("--figures", action=argparse.BooleanOptionalAction, default=True, help="draw the figures")
    parser.add_argument("--figure-task", default="reference", metavar="reference|SEED",
                        help="task of the figures and the GIF: 'reference' or a random-task seed")
    parser.add_argument("--gif", action=argparse.BooleanOptionalAction, default=None,
                        help="render an animated GIF of one episode (default: on with no --policy or "
                             "with --gif-policy, else off)")
    parser.add_argument("--gif-policy", metavar="SPEC", default=None,
                        help="policy of the GIF, scored or not; implies --gif (default: dme if scored, "
                             "else the first policy)")
    parser.add_argument("--solve-missing", action="store_true",
                        help="let 'optimal' solve tasks missing from its caches on the twin (seconds per "
                             "task after the first compile) into the user cache, "
                             "~/.cache/space-manipulator/optimal_cache.json (never the shipped one); "
                             "otherwise they are skipped")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.epilog = "Ctrl-C stops a run within seconds and writes the episodes finished so far as a partial board (exit 130)."
    return parser


def _positive(text: str) -> int:
    value = _integer(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _non_negative(text: str) -> int:
    value = _integer(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be non-negative, got {value}")
    return value


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None


def random_seeds(args: argparse.Namespace) -> list[int]:
    """The random-task seeds of ``--seeds`` or ``--seed``/``--episodes``.

    Raises:
        ValueError: a malformed list, a negative seed, or both ways of giving seeds.
    """
    if args.seeds is not None:
        if args.seed is not None or args.episodes is not None:
            raise ValueError("give the random tasks either as --seeds or as --seed/--episodes, not both")
        return parse_seeds(args.seeds)
    first = DEFAULT_SEED if args.seed is None else args.seed
    count = DEFAULT_EPISODES if args.episodes is None else args.episodes
    if first < 0:
        raise ValueError(f"--seed {first}: seeds are non-negative")
    return list(range(first, first + count))


def is_main_job(args: argparse.Namespace) -> bool:
    """Whether the arguments ask for the main job's board (every default policy, task and seed)."""
    return (args.policy is None and args.task == "both" and args.seeds is None and args.seed is None
            and args.episodes is None and args.figure_task == "reference" and args.gif_policy is None)


def default_out(args: argparse.Namespace) -> str:
    """``--out``'s default: ``results`` for the main job, a new folder under ``runs/evaluate`` for any other."""
    if is_main_job(args):
        return MAIN_OUT
    return _new_run_folder()


def _new_run_folder(suffix: str = "") -> str:
    stamp = dt.datetime.now(dt.timezone.utc).strftime("%Y%m%d-%H%M%S")
    path, n = os.path.join(RUNS_OUT, stamp + suffix), 1
    while os.path.exists(path):
        n += 1
        path = os.path.join(RUNS_OUT, f"{stamp}{suffix}-{n}")
    return path


def run_estimate(names: Sequence[str], episodes_per_policy: int, workers: int) -> tuple[int, float]:
    """Episodes and rough wall seconds of a run (:data:`EPISODE_SECONDS`, one core per worker)."""
    seconds = sum(EPISODE_SECONDS.get(name, TYPICAL_SECONDS) for name in names) * episodes_per_policy
    return len(names) * episodes_per_policy, seconds / max(1, workers)


def _warn(message: str) -> None:
    print(f"{PROG}: warning: {message}", file=sys.stderr)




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
    from evaluate.rollout import load_policy
    from evaluate.scoreboard import PolicyEntry, portable_path
    from policies import LearnedPolicy, OptimalControl

    entries: list[PolicyEntry] = []
    meta: list[dict[str, Any]] = []
    built: dict[str, Policy] = {}
    for spec in dict.fromkeys(s.strip() for s in specs):
        name = spec.partition(":")[0].strip().lower()
        kwargs: dict[str, Any] = {"solve_missing": solve_missing} if name in ("optimal", "limit") else {}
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
            policy.check_caches()  # the shipped cache must parse; a user cache that does not is one warning
            model_path = os.path.abspath(policy.cache_path)
            info["cache_exists"] = os.path.isfile(model_path)
        info["model_path"] = None if model_path is None else portable_path(model_path)
        entries.append(PolicyEntry(spec=spec, label=label, kwargs=kwargs, model_path=model_path))
        meta.append(info)
    return entries, meta, built


def _git_commit() -> str | None:
    from evaluate.scoreboard import REPO_ROOT as root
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
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in VERSIONED:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def _env_settings(task: str) -> dict[str, Any]:
    """The scored env's settings (``EnvSettings``, the ones that change a rollout) and the MJCF's time step."""
    from evaluate.rollout import make_env

    env = make_env(task)
    base = env.unwrapped
    settings = {"id": env.spec.id if env.spec else None, "kwargs": {"task": task}, **base.settings.rollout_dict(),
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
        seed = int(text)
    except ValueError:
        raise ValueError(f"--figure-task must be 'reference' or an integer seed, got {text!r}") from None
    if seed < 0:
        raise ValueError(f"--figure-task {seed}: seeds are non-negative")
    return "random", seed


def _figure_rollouts(policies: dict[str, Policy], task: str, seed: int | None) -> dict[str, Any]:
    """Recorded episodes {label: EpisodeResult} on the figure task (optimal skipped if not cached)."""
    from evaluate.rollout import make_env, run_episode

    results = {}
    for label, policy in policies.items():
        env = make_env(task, policy=policy)
        try:
            results[label] = run_episode(policy, env, seed=seed, record=True)
        except KeyError as err:
            _warn(f"figures: {label} skipped ({str(err).strip(chr(39))})")
        finally:
            env.close()
    return results


def _safe_name(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", label).strip("_") or "policy"


def _write_json(path: str, data: Any) -> None:
    with open(path, "w") as f:
        json.dump(_json_safe(data), f, indent=1, allow_nan=False, ensure_ascii=False)
        f.write("\n")


def _media(built: dict[str, Policy], figures: bool, gif_policy: tuple[str, Policy] | None,
           figure_task: tuple[str, int | None], out: str) -> dict[str, Any]:
    """Draw the figures and the GIF; a failure of either is one warning line, not a lost run."""
    written: dict[str, Any] = {"figures": {}, "gif": None}
    if figures:
        started = time.perf_counter()
        print(f"drawing the figures: {len(built)} recorded episodes on the figure task …", flush=True)
        try:
            from evaluate.figures import make_figures  # matplotlib only when drawing

            recorded = _figure_rollouts(built, *figure_task)
            written["figures"] = {k: os.path.basename(p) for k, p in make_figures(recorded, out).items()}
            print(f"drew {len(written['figures'])} figures ({time.perf_counter() - started:.1f} s)", flush=True)
        except Exception as err:  # noqa: BLE001 (the results are written; report and go on)
            _warn(f"figures skipped: {type(err).__name__}: {_first_line(err)}")
    if gif_policy is not None:
        label, policy = gif_policy
        path = os.path.join(out, f"episode_{_safe_name(label)}.gif")
        started = time.perf_counter()
        print(f"rendering the GIF of {label} …", flush=True)
        try:
            from evaluate.animation import write_gif

            with warnings.catch_warnings():  # without a display GLFW warns twice before MuJoCo fails
                warnings.filterwarnings("ignore", module="glfw")
                write_gif(policy, path, task=figure_task[0], seed=figure_task[1])
            written["gif"] = {"file": os.path.basename(path), "policy": label, "task": figure_task[0],
                              "seed": figure_task[1]}
            print(f"rendered {os.path.basename(path)} ({time.perf_counter() - started:.1f} s)", flush=True)
        except KeyError as err:
            _warn(f"gif skipped: {_first_line(err)}")
        except Exception as err:  # noqa: BLE001 (MuJoCo/OpenGL raise many types when there is no display)
            _warn(f"gif skipped: {type(err).__name__}: {_first_line(err)}; {RENDER_FIX}")
    return written


def _first_line(err: BaseException) -> str:
    text = str(err).strip().strip("'\"")
    return text.splitlines()[0] if text else ""


def _write_board(out: str, rows: list[dict[str, Any]], aggregates: dict[str, Any], table: str,
                 task_sets: dict[str, list[int | None]], figure_task: tuple[str, int | None],
                 policy_meta: list[dict[str, Any]]) -> None:
    """results.json, results.csv and scoreboard.txt: files that depend only on the tree and the packages."""
    from evaluate import scoreboard

    report = {
        "metadata": {
            "seeds": task_sets, "env": {task: _env_settings(task) for task in task_sets},
            "baseline": BASELINE,
            "figure_task": {"task": figure_task[0], "seed": figure_task[1]},
            "definitions": {"episode_torque": "∫Σ|τᵢ|dt [N·m·s]", "episode_torque_l2": "∫‖τ‖₂dt [N·m·s]",
                            "torque aggregates": "successful episodes only",
                            "ratio_of_medians": "median(τ) / median(τ_pinv), pinv on the tasks the policy ran",
                            "median_task_ratio": "median over tasks both solve of τ/τ_pinv",
                            "angles": "rad unless the key ends in _deg", "lengths": "m unless the key ends in _mm"},
            "run_metadata": f"{RUN_METADATA} (not committed: time, commit, platform, versions, timings)",
        },
        "policies": policy_meta,
        "aggregates": aggregates,
        "episodes": rows,
    }
    _write_json(os.path.join(out, "results.json"), report)
    scoreboard.write_csv(os.path.join(out, "results.csv"), rows)
    with open(os.path.join(out, "scoreboard.txt"), "w") as f:
        f.write(table + "\n")


def _gif_policy(args: argparse.Namespace, specs: Sequence[str], built: dict[str, Policy]
                ) -> tuple[str, Policy] | None:
    """The GIF's (label, policy), or None for no GIF; a GIF policy need not be scored.

    Raises:
        PolicySpecError: the GIF's policy cannot be built.
    """
    from evaluate.rollout import load_policy

    if not (args.gif or (args.gif is None and (args.policy is None or args.gif_policy is not None))):
        return None
    wanted = _label(args.gif_policy) if args.gif_policy else (
        "dme" if "dme" in built else _label(specs[0]))  # the first policy asked for
    policy = built.get(wanted)
    if policy is None:
        gif_name = args.gif_policy.partition(":")[0].strip().lower()
        policy = load_policy(args.gif_policy, **({"solve_missing": args.solve_missing} if gif_name in ("optimal", "limit") else {}))
    return wanted, policy


def _announce(args: argparse.Namespace, out: str, chosen_out: bool, specs: Sequence[str],
              task_sets: dict[str, list[int | None]]) -> None:
    """Where a run that is not the main job writes, and a long run's size and time, before it starts."""
    if not chosen_out and out != MAIN_OUT:
        print(f"writing to {out} (not the committed {MAIN_OUT}/: this is not the main job; --out chooses)", flush=True)
    episodes, seconds = run_estimate([spec.partition(":")[0].strip().lower() for spec in specs],
                                     sum(len(v) for v in task_sets.values()), args.workers)
    if seconds > LONG_RUN_SECONDS:
        print(f"{episodes:,} episodes on {args.workers} workers: about {seconds / 3600:.1f} h "
              f"({seconds / 60:,.0f} min); Ctrl-C stops it and writes the episodes finished so far", flush=True)


def _write_partial(rows: list[dict[str, Any]], total: int, task_sets: dict[str, list[int | None]],
                   policy_meta: list[dict[str, Any]], out: str | None) -> int:
    """After Ctrl-C: the finished episodes as a partial board (never over the committed one); exit 130."""
    from evaluate import scoreboard

    out = out or _new_run_folder("-partial")
    os.makedirs(out, exist_ok=True)
    scoreboard.decision_times(rows)
    aggregates = scoreboard.aggregate(rows)
    table = scoreboard.format_scoreboard(aggregates, task_sets)
    _write_json(os.path.join(out, "results.json"), {
        "metadata": {"partial": True, "episodes_finished": len(rows), "episodes_asked": total, "seeds": task_sets,
                     "baseline": BASELINE},
        "policies": policy_meta, "aggregates": aggregates, "episodes": rows})
    scoreboard.write_csv(os.path.join(out, "results.csv"), rows)
    with open(os.path.join(out, "scoreboard.txt"), "w") as f:
        f.write(f"PARTIAL: {len(rows)} of {total} episodes (interrupted)\n{table}\n")
    print(f"{PROG}: interrupted: wrote a partial board of {len(rows)} of {total} episodes to {out}", file=sys.stderr,
          flush=True)
    return 130


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m evaluate`` / ``space-manipulator-evaluate``; the exit status."""
    single_threaded()
    args = parse_args(build_parser(), argv)
    if isinstance(args, int):
        return args
    started = time.perf_counter()
    try:
        seeds = random_seeds(args)
    except ValueError as err:
        return refuse(PROG, str(err))
    if args.gif is False and args.gif_policy is not None:
        return refuse(PROG, "--gif-policy asks for a GIF and --no-gif for none; drop one")

    specs = list(args.policy or DEFAULT_POLICIES)
    try:  # cheap checks first: a refusal costs no MuJoCo, numba or torch
        figure_task = _figure_task(args.figure_task)
        names = [check_spec(s)[0] for s in specs + ([args.gif_policy] if args.gif_policy else [])][:len(specs)]
    except ValueError as err:
        return refuse(PROG, str(err))
    from evaluate import scoreboard
    from evaluate.rollout import PolicySpecError
    from policies.optimal.cache import CacheError

    for model, skipped in ((SHIPPED_MODEL, ("ppo", "ppo-checked")), (SCRATCH_MODEL, ("ppo-scratch",)),
                           (PATH_MODEL, ("ppo-path", "ppo-path-checked"))):
        if args.policy is None and not os.path.isfile(model):
            _warn(f"no shipped agent at {scoreboard.portable_path(model)}; scoring without {' and '.join(skipped)}")
            specs = [s for s in specs if s not in skipped]
            names = [check_spec(s)[0] for s in specs]
    try:
        add_baseline = BASELINE not in names
        entries, policy_meta, built = resolve_policies([BASELINE] * add_baseline + specs, args.solve_missing)
        gif_policy = _gif_policy(args, specs, built)
    except (PolicySpecError, CacheError) as err:
        return refuse(PROG, str(err))
    if add_baseline:
        _warn(f"added {BASELINE} as the baseline of the torque ratios")

    task_sets: dict[str, list[int | None]] = {}
    if args.task in ("reference", "both"):
        task_sets["reference"] = [None]
    if args.task in ("random", "both"):
        task_sets["random"] = list(seeds)
    chosen_out = args.out is not None
    out = args.out if chosen_out else default_out(args)
    try:
        os.makedirs(out, exist_ok=True)
    except OSError as err:
        return refuse(PROG, f"cannot create --out {out!r}: {err.strerror or err}")
    _announce(args, out, chosen_out, [e.spec for e in entries], task_sets)

    outcome = scoreboard.run_board(entries, task_sets, workers=args.workers, progress=not args.quiet, built=built)
    rows = outcome.rows
    if outcome.interrupted:
        return _write_partial(rows, outcome.total, task_sets, policy_meta, out if chosen_out else None)
    for label in dict.fromkeys(r["policy"] for r in rows):
        skipped = [r for r in rows if r["policy"] == label and r["status"] == "skipped"]
        if skipped:
            which = "limit" if label.partition(":")[0] == "limit" else "optimal-control"
            _warn(f"{label}: {len(skipped)} of {sum(r['policy'] == label for r in rows)} tasks skipped "
                  f"(not in the {which} cache; --solve-missing solves them)")
    decision_ms = scoreboard.decision_times(rows)  # timings go to run_metadata.json only
    aggregates = scoreboard.aggregate(rows)
    table = scoreboard.format_scoreboard(aggregates, task_sets)
    print(table)
    for label, t in decision_ms.items():
        later = (f"later decisions {t['later_median_ms']:.1f} ms (p99 {t['later_p99_ms']:.1f}, max "
                 f"{t['later_max_ms']:.1f}), " if "later_median_ms" in t else "")
        print(f"{label}: first decision {t['first_median_ms']:.1f} ms (median of {t['episodes']} episodes; max "
              f"{t['first_max_ms']:.0f}), {later}per episode {t['episode_median_ms']:.1f} ms; one core per worker")
    eval_seconds = time.perf_counter() - started

    # The results first, in files that depend only on the tree: a rerun rewrites the same bytes.
    _write_board(out, rows, aggregates, table, task_sets, figure_task, policy_meta)

    outputs = _media(built, args.figures, gif_policy, figure_task, out)
    written = ["results.json", "results.csv", "scoreboard.txt", *outputs["figures"].values()]
    if outputs["gif"]:
        written.append(outputs["gif"]["file"])
    _write_json(os.path.join(out, RUN_METADATA), {
        "timestamp": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "git_commit": _git_commit(), "platform": platform.platform(), "versions": _versions(),
        "argv": list(sys.argv[1:] if argv is None else argv), "cwd": os.getcwd(), "out": os.path.abspath(out),
        "workers": args.workers, "evaluation_seconds": round(eval_seconds, 2),
        "total_seconds": round(time.perf_counter() - started, 2), "decision_ms": decision_ms, "outputs": outputs,
        "model_paths": {e.label: e.model_path for e in entries if e.model_path},
    })
    print(f"\nwrote {', '.join(written)} and {RUN_METADATA} to {out} ({time.perf_counter() - started:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
