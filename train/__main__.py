"""``python -m train``: train PPO on SpaceManipulator-v0 (see ``--help``)."""

from __future__ import annotations

import sys

from train.config import build_parser, resolve


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.seed >= 1000:
        parser.error("--seed must be below 1000; seeds 1000+ are reserved for evaluation")
    try:
        run, ppo_kwargs = resolve(args)
    except (FileNotFoundError, ValueError) as err:
        parser.error(str(err))
    from train.trainer import train  # heavy imports only after the flags are valid

    try:
        folder = train(args, run, ppo_kwargs)
    except (FileNotFoundError, ValueError) as err:
        print(f"{parser.prog}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    print(f"saved run to {folder}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
