"""``python -m evaluate.benchmark``: see :mod:`evaluate.benchmark`."""

import sys

from evaluate.benchmark.cli import main

sys.exit(main())
