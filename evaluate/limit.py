"""``python -m evaluate.limit``: the physical limit beside the paper, the trade-off, and the limit cache's summary.

    python -m evaluate.limit                 # solves the reference task's sweep once (minutes), then draws
    python -m evaluate.limit --no-solve      # only what results/limit/reference_sweep.json holds

Writes to ``--out`` (default ``results/limit/``):

* ``reference_sweep.json``: the reference task's limit at tube widths :data:`SWEEP_TUBES` (0 = exact
  tracking; final tolerance 0.9 cm), each solved (``policies.limit.build.solve_task_entry``) and replayed in
  MuJoCo; a rerun solves only the widths it lacks;
* ``summary.txt`` / ``summary.json``: the paper's table on the reference task (pinv : DME : the cache : the
  limit at 0, 0.5, 1, 2 and 4.5 cm, beside the paper's 1 : 0.569 : 0.243), every policy's measured torque
  and worst hand error there, and the shipped limit cache's summary on 1000–1099 (tube limit / pinv, the
  exact limit / the cache, replay drift, solve times);
* ``tradeoff.png``: torque against the allowed tracking error (the limit's curve) with every policy at
  its own worst hand error, the paper's ratios marked;
* ``limit_motion.png``, ``limit_joint_angles.png``, ``limit_joint_torques.png``: the paper's Figs. 5–7
  for pinv, the cache and the limit (exact and tube); ``limit_hand_path.png``: the hand's path in its
  tube and its error against time.

Every torque is MuJoCo's (each policy's episode; the limit's torques through the env's ``torque`` mode).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Any, Sequence

from envs.cli import DefaultsFormatter, OneLineParser, parse_args, refuse, single_threaded

PROG = "python -m evaluate.limit"
#: Tube widths [m] of the reference task's sweep (0: exact tracking); the last is the env's rule less its margin.
SWEEP_TUBES = (0.0, 0.0025, 0.005, 0.01, 0.02, 0.03, 0.045)
#: The tube widths of the paper's table (the README's columns).
TABLE_TUBES = (0.0, 0.005, 0.01, 0.02, 0.045)
#: The paper's ratios on its task (§4.2): DME / norm minimization and the SCGRA optimum / norm minimization.
PAPER = {"dme": 0.569, "optimal": 0.243}
#: The policies measured on the reference task beside the limit.
POLICIES = ("pinv", "dme", "rns", "optimal", "ppo", "ppo-checked", "mpc")


def _sweep_config(tube: float):
    """The sweep's OCP at ``tube`` [m]: the cache's ``exact`` problem with the tube's width."""
    import dataclasses

    from policies.limit.cache import problem_config

    return dataclasses.replace(problem_config("exact"), tube=float(tube))


def solve_sweep(path: str, tubes: Sequence[float], solve: bool) -> dict[str, dict[str, Any]]:
    """{str(tube): entry} of the reference task, read from ``path`` and, with ``solve``, the missing widths
    solved into it (after each, so an interrupted sweep keeps what it solved)."""
    from policies.limit.config import config_dict

    held: dict[str, dict[str, Any]] = {}
    if os.path.isfile(path):
        with open(path) as f:
            held = json.load(f)
    for tube in tubes:
        key = f"{tube:g}"
        config = _sweep_config(tube)
        if key in held and held[key].get("config") == config_dict(config):
            continue
        if not solve:
            held.pop(key, None)
            continue
        from policies.limit.build import solve_entry

        print(f"solving the reference task's limit in a {tube * 100:g} cm tube …", flush=True)
        held[key] = {"config": config_dict(config), **solve_entry(config, None)}
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        with open(path, "w") as f:
            json.dump(dict(sorted(held.items(), key=lambda kv: float(kv[0]))), f, indent=None, separators=(",", ":"))
            f.write("\n")
    return {k: v for k, v in held.items() if float(k) in tubes}


def _episodes(sweep: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Every policy's recorded MuJoCo episode on the reference task, and each sweep entry's replay
    (``limit <width> cm``), through the env's ``torque`` mode."""
    from evaluate.rollout import make_env, run_episode
    from policies import make_policy
    from policies.limit.policy import LimitPolicy

    out: dict[str, Any] = {}
    for spec in POLICIES:
        policy = make_policy(spec, **({"solve_missing": False} if spec == "optimal" else {}))
        env = make_env("reference", policy)
        out[spec] = run_episode(policy, env, record=True)
        env.close()
    for key, entry in sweep.items():
        policy = LimitPolicy(entry=entry)
        env = make_env("reference", policy)
        out[_label(key)] = run_episode(policy, env, record=True)
        env.close()
    return out


def _label(tube: str) -> str:
    return f"limit {float(tube) * 100:g} cm"


def cache_summary(problems: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Per problem, over the shipped cache's random tasks (1000–1099) and the reference task: counts, ratios
    (median, range) to pinv and to the cache, the exact limit's gap to the cache, drift, solve times."""
    from policies.limit.cache import _spread, entries_summary, shipped_problems

    out: dict[str, Any] = {}
    order = [n for n in shipped_problems() if n in problems] + [n for n in problems if n not in shipped_problems()]
    for name in order:
        problem = problems[name]
        entries = [e for e in problem["tasks"].values() if e["seed"] is not None]
        ref = [e for e in problem["tasks"].values() if e["seed"] is None]
        if not entries:
            continue
        out[name] = {**entries_summary(entries),
                     "reference_over_pinv": ref[0]["episode_torque"] / ref[0]["pinv_torque"] if ref else None}
        base, _, limit = name.partition("@")
        if limit and base in problems:  # what the torque limit costs: over the tasks both problems hold
            held = problems[base]["tasks"]
            ratios = [e["episode_torque"] / held[k]["episode_torque"] for k, e in problem["tasks"].items()
                      if k in held and e["seed"] is not None]
            out[name]["over_unlimited"] = _spread(ratios) if ratios else None
    return out


def format_summary(reference: dict[str, Any], sweep: dict[str, Any], cache: dict[str, Any]) -> str:
    """The summary's text: the paper's table, every episode, the cache's summary (``sweep`` keyed by width)."""
    pinv = reference["pinv"]["torque"]
    lines = [f"Reference task (paper §4), MuJoCo; × pinv's {pinv:.2f} N·m·s", "",
             "the paper's table:"]
    cols = ["pinv", "dme", "optimal (cache)"] + [("limit, exact" if t == 0 else f"limit {t * 100:g} cm")
                                                 for t in TABLE_TUBES]
    values = [1.0, reference["dme"]["torque"] / pinv, reference["optimal"]["torque"] / pinv] + [
        sweep[f"{t:g}"]["torque"] / pinv if f"{t:g}" in sweep else float("nan") for t in TABLE_TUBES]
    lines.append("  " + " | ".join(f"{c:>15s}" for c in cols))
    lines.append("  " + " | ".join(f"{v:15.3f}" for v in values))
    lines.append("  " + " | ".join(f"{v:>15s}" for v in ["1", f"{PAPER['dme']}", f"{PAPER['optimal']} (SCGRA)"]
                                    + [""] * len(TABLE_TUBES)) + "   <- the paper (§4.2)")
    lines += ["", "every episode: torque [N·m·s], × pinv, worst hand error [mm], peak |τ| per tick [N·m], success"]
    for label, r in {**reference, **{_label(k): v for k, v in sweep.items()}}.items():
        lines.append(f"  {label:16s} {r['torque']:9.2f} {r['torque'] / pinv:7.3f} {r['max_error_mm']:8.2f} "
                     f"{r['peak_torque']:8.1f}  {r['success']}")
    lines += ["", "the shipped limit cache (policies/pretrained/limit_cache.json), seeds 1000-1099:"]
    for name, c in cache.items():
        p, k = c["limit_over_pinv"], c["limit_over_cache"]
        lines.append(
            f"  {name:8s} {c['successes']}/{c['tasks']} succeed, {c['converged']} converged; limit/pinv median "
            f"{p['median']:.3f} ({p['min']:.3f}-{p['max']:.3f}); limit/cache median {k['median']:.3f} "
            f"({k['min']:.3f}-{k['max']:.3f}, {c['above_cache']} above 1); |replay/OCP - 1| max "
            f"{c['max_abs_drift']:.1e}; worst hand error {c['max_error_max_mm']:.1f} mm, final "
            f"{c['final_error_max_mm']:.2f} mm; peak |τ| median {c['peak_torque']['median']:.0f} N·m "
            f"(max {c['peak_torque']['max']:.0f}); CPU per solve median {c['cpu_per_solve_s']['median']:.1f} s "
            f"(max {c['cpu_per_solve_s']['max']:.1f}, {c['solves_over_60s']} over 60 s), per task (both warm starts) "
            f"median {c['cpu_per_task_s']['median']:.1f} s, total {c['cpu_total_min']:.0f} CPU-min")
        warm = "; ".join(f"from {w}: median {v['cpu_s']['median']:.1f} s, max {v['cpu_s']['max']:.0f} s, {v['over_60s']} "
                         f"over 60 s, kept on {v['won']} tasks" for w, v in c["by_warm_start"].items())
        lines.append(f"           by warm start: {warm}; state drift MuJoCo - OCP median {c['state_drift']['median']:.1e}, "
                     f"max {c['state_drift']['max']:.1e}")
        if c.get("over_unlimited"):
            u = c["over_unlimited"]
            lines.append(f"           / the unlimited problem on the same tasks: median {u['median']:.4f}, max "
                         f"{u['max']:.3f}; the reference task {c['reference_over_pinv']:.3f} x pinv")
    return "\n".join(lines)


def _measured(result) -> dict[str, Any]:
    info = result.info
    return {"torque": float(info["episode_torque"]), "max_error_mm": 1e3 * float(info["max_hand_error"]),
            "final_error_mm": 1e3 * float(info["final_hand_error"]),
            "peak_torque": float(info["episode_peak_torque"]), "success": bool(info["success"])}


def plot_tradeoff(reference: dict[str, Any], sweep: dict[str, Any], path: str) -> str:
    """Torque / pinv against the allowed tracking error: the limit's curve, every policy at its worst error."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pinv = reference["pinv"]["torque"]
    tubes = sorted(sweep, key=float)
    fig, ax = plt.subplots(figsize=(7.2, 4.6), layout="constrained")
    ax.plot([float(t) * 100 for t in tubes], [sweep[t]["torque"] / pinv for t in tubes], "o-", color="k",
            label="the limit (OCP, MuJoCo replay): least torque with the hand within the tube")
    for i, (label, r) in enumerate(reference.items()):
        ax.plot(r["max_error_mm"] / 10, r["torque"] / pinv, "s", color=f"C{i}", ms=7,
                label=f"{label} (at its worst hand error)")
    for name, value in PAPER.items():
        ax.axhline(value, ls=":", color="grey")
        ax.text(4.9, value, f"paper: {'DME' if name == 'dme' else 'SCGRA optimum'} {value}", ha="right",
                va="bottom", fontsize=8, color="grey")
    ax.axvline(5.0, ls="--", color="crimson", lw=1)
    ax.text(4.95, 0.02, "success rule: 5 cm", color="crimson", fontsize=8, ha="right", va="bottom",
            transform=ax.get_xaxis_transform())
    ax.set_xlabel("allowed (limit) or worst (policies) hand error from the reference [cm]")
    ax.set_ylabel("∫Σ|τᵢ|dt / pinv's")
    ax.set_xlim(-0.15, 5.3)
    ax.set_ylim(0, max(1.15, max(r["torque"] / pinv for r in reference.values()) * 1.05))
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title("Reference task: torque against the tracking error allowed")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_hand_path(results: dict[str, Any], tubes: dict[str, float], path: str) -> str:
    """The hand's path with its tube (left) and its distance to the reference against time (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.4), layout="constrained")
    first = next(iter(results.values())).trace
    line = first.reference
    left.plot(line[:, 0], line[:, 1], "k--", lw=1, label="reference line")
    for i, (label, result) in enumerate(results.items()):
        trace = result.trace
        error = np.hypot(*(trace.hand - trace.reference).T)
        left.plot(trace.hand[:, 0], trace.hand[:, 1], "-", color=f"C{i}", label=label)
        right.plot(trace.t, 100 * error, "-", color=f"C{i}", label=label)
        if tubes.get(label):
            right.axhline(100 * tubes[label], color=f"C{i}", ls=":", lw=1)
    picks = np.linspace(0, len(first.t) - 1, 11).round().astype(int)  # every second
    for k in picks:  # the rule: within 5 cm of the reference point at that time
        left.add_patch(plt.Circle(line[k], 0.05, fill=False, color="crimson", lw=0.8))
    for i, result in enumerate(results.values()):
        left.plot(*result.trace.hand[picks].T, "o", color=f"C{i}", ms=3)
    right.axhline(5.0, color="crimson", lw=0.8, label="success rule (5 cm)")
    left.set_aspect("equal")
    left.set_xlabel("x [m]")
    left.set_ylabel("y [m]")
    left.set_title("hand path; dots and red 5 cm circles every 1 s")
    left.legend(fontsize=8)
    right.set_xlabel("t [s]")
    right.set_ylabel("hand error from the reference [cm]")
    right.set_title("hand error (dotted: each limit's tube)")
    right.grid(True, alpha=0.3)
    right.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog=PROG, description=__doc__.split("\n\n")[0], formatter_class=DefaultsFormatter)
    p.add_argument("--out", default=os.path.join("results", "limit"), help="folder of the outputs")
    p.add_argument("--no-solve", action="store_true", help="solve nothing: use the sweep's held widths only")
    p.add_argument("--cache", default=None, help="the limit cache to summarize (default: the shipped one)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(build_parser(), argv)
    if isinstance(args, int):
        return args
    single_threaded()
    from policies.limit.cache import DEFAULT_CACHE, LimitCacheError, read

    try:
        problems = read(args.cache or DEFAULT_CACHE)
    except LimitCacheError as err:
        return refuse(PROG, str(err))
    if args.no_solve is False:
        try:
            import casadi  # noqa: F401
        except ImportError:
            return refuse(PROG, 'solving needs casadi: pip install -e ".[limit]" (or --no-solve)')
    sweep_entries = solve_sweep(os.path.join(args.out, "reference_sweep.json"), SWEEP_TUBES, not args.no_solve)
    episodes = _episodes(sweep_entries)
    reference = {k: _measured(v) for k, v in episodes.items() if not k.startswith("limit ")}
    sweep = {k: _measured(episodes[_label(k)]) for k in sweep_entries}
    for key, entry in sweep_entries.items():
        sweep[key]["ocp_objective"] = entry["objective"]
        sweep[key]["replay_over_objective"] = sweep[key]["torque"] / entry["objective"]
    cache = cache_summary(problems)
    text = format_summary(reference, sweep, cache)
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "summary.txt"), "w") as f:
        f.write(text + "\n")
    with open(os.path.join(args.out, "summary.json"), "w") as f:
        json.dump({"reference": reference, "sweep": sweep, "paper": PAPER, "cache": cache}, f, indent=1)
        f.write("\n")
    print(text)
    from evaluate.figures import plot_joint_angles, plot_joint_torques, plot_motion

    shown = {"pinv": episodes["pinv"], "optimal (cache)": episodes["optimal"]}
    tubes = {}
    for key in ("0", "0.045"):
        if _label(key) in episodes:
            label = "limit, exact" if key == "0" else f"limit, {float(key) * 100:g} cm tube"
            shown[label] = episodes[_label(key)]
            tubes[label] = float(key)
    plot_tradeoff(reference, sweep, os.path.join(args.out, "tradeoff.png"))
    plot_motion(shown, os.path.join(args.out, "limit_motion.png"))
    plot_joint_angles(shown, os.path.join(args.out, "limit_joint_angles.png"))
    plot_joint_torques(shown, os.path.join(args.out, "limit_joint_torques.png"))
    plot_hand_path(shown, tubes, os.path.join(args.out, "limit_hand_path.png"))
    print(f"wrote summary.txt, summary.json and 5 figures to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
