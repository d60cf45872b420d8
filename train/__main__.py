"""``python -m train``: train PPO or SAC on SpaceManipulator-v0, or search its settings with ``--optimize`` (see ``--help``).

Exit status: 0 when done, 2 for bad flags or settings (one line; nothing written),
130 after Ctrl-C (model, normalization statistics and metadata saved first).
"""

from __future__ import annotations

import os
import sys

from envs.cli import refuse, single_threaded
from train.cli import (
    DEFAULT_LOG_FOLDER,
    build_parser,
    check_optimize_flags,
    find_run_folder,
    next_run_folder,
    resolve,
)
from train.config import CONFIG_FILE, DEFAULT_ENV


def main(argv: list[str] | None = None) -> int:
    single_threaded()
    parser = build_parser()
    args = parser.parse_args(argv)

    def fail(err: Exception) -> int:
        return refuse(parser.prog, str(err))

    try:
        check_optimize_flags(args)
        if args.optimize:
            return optimize_main(args, resolve(args), fail)
        if args.resume:
            folder = find_run_folder(args.resume)
            cfg = resolve(args, run_folder=folder)
        else:
            cfg = resolve(args)
            log_folder = args.log_folder or DEFAULT_LOG_FOLDER
            folder = (os.path.join(log_folder, cfg.algo.name, args.name) if args.name
                      else next_run_folder(log_folder, cfg.algo.name, args.env or DEFAULT_ENV))
            if os.path.isfile(os.path.join(folder, CONFIG_FILE)):
                raise ValueError(f"run folder {folder} already holds a run; continue it with --resume {folder} "
                                 f"or pick another --name")
    except (FileNotFoundError, ValueError) as err:
        return fail(err)

    from train.interrupt import flush_quietly, say
    from train.trainer import train  # heavy imports only after the flags are valid

    try:
        result = train(cfg, folder, resume=args.resume, device=args.device, tensorboard=args.tensorboard,
                       progress_bar=not args.no_progress_bar)
    except (FileNotFoundError, ValueError) as err:
        return fail(err)
    except KeyboardInterrupt:  # before training started: nothing was written
        say("Interrupted before training started", sys.stderr)
        return 130
    finally:
        flush_quietly()
    if result.interrupted:
        say(f"Interrupted at {result.num_timesteps} steps: saved the run to {result.folder} "
            f"(checkpoint {result.checkpoint})", sys.stderr)
        flush_quietly()
        return 130
    say(f"saved run to {result.folder}")
    flush_quietly()
    return 0


def optimize_main(args, cfg, fail) -> int:
    """``--optimize``: the Optuna study (``train.optimize``) on ``cfg``; exit status as :func:`main`'s."""
    from train.interrupt import flush_quietly
    from train.trainer import check_env

    try:
        check_env(cfg)  # before the study's storage is written
        from train.optimize import optimize

        optimize(cfg, args)
    except (FileNotFoundError, ValueError) as err:
        return fail(err)
    except KeyboardInterrupt:
        print("Interrupted: the study keeps the trials that finished", file=sys.stderr)
        return 130
    finally:
        flush_quietly()
    return 0


if __name__ == "__main__":
    sys.exit(main())
