"""``python -m train.plan_heads``: fit K plan heads to the training set's optima, winner-takes-all.

Each task's optimum (12 B-spline coefficients) is a target; the network predicts K plans per task,
and each task pulls mostly on the head nearest its optimum (relaxed winner-takes-all: weight 1 − ε
on the nearest head's squared error, ε/(K − 1) on the others, so no head is left without data).
Validation: on the validation set's tasks, the twin's torque of the best of the K plans over the
optimum's (``--validation-dataset``; printed, and written beside the heads as JSON).

    python -m train.plan_heads --heads 16 --out policies/pretrained/plan_heads.npz
"""

from __future__ import annotations

import json
import sys
import time
from typing import Sequence

import numpy as np

from envs import metrics
from envs.cli import DefaultsFormatter, OneLineParser, refuse, single_threaded

PROG = "python -m train.plan_heads"


def fit(seeds: np.ndarray, coefficients: np.ndarray, heads: int, epochs: int, hidden: int = 256,
        learning_rate: float = 1e-3, batch: int = 256, relax: float = 0.05, seed: int = 0,
        log=print) -> "PlanHeads":  # noqa: F821 (the return type loads with torch)
    """Fit heads to tasks ``seeds`` [N] (random-task seeds) and their optima ``coefficients`` [N × n_coef]."""
    import torch

    from envs.settings import EnvSettings
    from envs.twin import Twin
    from policies.action_modes import task_features
    from policies.plan_heads import PlanHeads

    torch.manual_seed(seed)
    tasks = Twin(EnvSettings.from_kwargs({"task": "random"})).tasks_from_seeds([int(s) for s in seeds])
    x = task_features(tasks["q_start"], tasks["delta"])
    mean_x, std_x = x.mean(0), x.std(0) + 1e-6
    mean_y, std_y = coefficients.mean(0), coefficients.std(0) + 1e-9
    X = torch.as_tensor((x - mean_x) / std_x, dtype=torch.float32)
    Y = torch.as_tensor((coefficients - mean_y) / std_y, dtype=torch.float32)
    n_coef = coefficients.shape[1]
    net = torch.nn.Sequential(torch.nn.Linear(X.shape[1], hidden), torch.nn.Tanh(), torch.nn.Linear(hidden, hidden),
                              torch.nn.Tanh(), torch.nn.Linear(hidden, heads * n_coef))
    optimizer = torch.optim.Adam(net.parameters(), learning_rate)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, epochs)
    eps = relax if heads > 1 else 0.0
    started = time.perf_counter()
    for epoch in range(epochs):
        total = 0.0
        for idx in torch.randperm(len(X)).split(batch):
            error = ((net(X[idx]).view(-1, heads, n_coef) - Y[idx, None]) ** 2).mean(-1)  # [B × K]
            weight = torch.full_like(error, eps / max(heads - 1, 1))
            weight.scatter_(1, error.argmin(1, keepdim=True), 1.0 - eps)
            loss = (weight * error).sum(1).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total += float(loss.detach()) * len(idx)
        schedule.step()
        if log and (epoch + 1) % max(1, epochs // 5) == 0:
            log(f"epoch {epoch + 1}/{epochs}: loss {total / len(X):.4f} ({time.perf_counter() - started:.0f} s)")
    linear = [m for m in net if isinstance(m, torch.nn.Linear)]
    return PlanHeads(weights=tuple(m.weight.detach().double().numpy() for m in linear),
                     biases=tuple(m.bias.detach().double().numpy() for m in linear),
                     input_mean=mean_x, input_std=std_x, output_mean=mean_y, output_std=std_y, heads=heads)


def best_of_heads(heads: "PlanHeads", seeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # noqa: F821
    """(the exact twin's torque of the best successful plan [N] (+inf if none), its head [N]) on tasks ``seeds``."""
    from envs.settings import EnvSettings
    from envs.twin import Twin
    from policies.optimal import agent_step_basis

    twin = Twin(EnvSettings.from_kwargs({"task": "random"}))
    tasks = twin.tasks_from_seeds([int(s) for s in seeds])
    plans = heads.coefficients(tasks["q_start"], tasks["delta"])  # [N × K × n_coef]
    basis = agent_step_basis(heads.n_coef, twin.settings)
    out = twin.rollout(np.repeat(tasks, heads.heads), plans.reshape(-1, heads.n_coef) @ basis.T)
    torque = np.where(out.success, out.torque, np.inf).reshape(len(tasks), heads.heads)
    return torque.min(1), torque.argmin(1)


def build_parser() -> OneLineParser:
    p = OneLineParser(prog=PROG, description=__doc__.split("\n\n")[0], formatter_class=DefaultsFormatter)
    p.add_argument("--dataset", default="train/data/optimal_profiles", help="the training set (seeds ≥ 10000)")
    p.add_argument("--tasks", type=int, default=0, help="its first N tasks (0: all)")
    p.add_argument("--validation-dataset", default="train/data/validation_profiles",
                   help="the validation set (seeds 0–999)")
    p.add_argument("--heads", type=int, default=16, help="K, plans per task")
    p.add_argument("--epochs", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="policies/pretrained/plan_heads.npz", help="where the heads go (.npz)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    single_threaded()
    args = build_parser().parse_args(argv)
    if args.heads < 1 or args.epochs < 1 or args.tasks < 0:
        return refuse(PROG, "--heads and --epochs must be at least 1, --tasks non-negative")
    if not args.out.endswith(".npz"):
        return refuse(PROG, f"--out must name a .npz file, got {args.out!r}")
    from policies import profile_set
    from train.stages import check_seed_range

    try:
        train_set = profile_set.load(args.dataset)
        validation = profile_set.load(args.validation_dataset)
        check_seed_range(args.dataset, train_set.seed, training=True)
        check_seed_range(args.validation_dataset, validation.seed, training=False)
    except (FileNotFoundError, ValueError) as err:
        return refuse(PROG, str(err))
    if args.tasks:
        train_set = train_set.select(slice(0, args.tasks))
    train_set = train_set.select(train_set.success)  # failed solves teach nothing
    print(f"fitting {args.heads} heads to {len(train_set):,} optima, {args.epochs} epochs", flush=True)
    started = time.perf_counter()
    heads = fit(train_set.seed, train_set.coefficients, args.heads, args.epochs, seed=args.seed)
    seconds = time.perf_counter() - started
    torque, head = best_of_heads(heads, validation.seed)
    # failed="worst": a task no head solves counts as +inf, so that failing shows in the heads' score.
    ratio = metrics.summarize(metrics.paired_ratios(np.where(np.isfinite(torque), torque, np.nan),
                                                    validation.twin_torque, failed="worst"))
    report = {"tasks": len(train_set), "heads": args.heads, "epochs": args.epochs, "seed": args.seed,
              "fit_seconds": round(seconds, 1), "validation_tasks": len(validation),
              "validation_best_to_optimum_median": ratio.median,
              "validation_best_to_optimum_p90": ratio.p90,
              "validation_heads_used": np.bincount(head, minlength=args.heads).tolist()}
    heads.save(args.out)
    with open(args.out[:-len(".npz")] + ".json", "w") as f:
        json.dump(report, f, indent=1)
        f.write("\n")
    print(f"validation (twin, {len(validation)} tasks): best of {args.heads} plans / optimum median "
          f"{report['validation_best_to_optimum_median']:.3f}, p90 {report['validation_best_to_optimum_p90']:.3f}; "
          f"wrote {args.out} ({seconds:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
