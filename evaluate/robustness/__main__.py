"""``python -m evaluate.robustness``: see :mod:`evaluate.robustness`."""

import sys

from evaluate.robustness.cli import main

sys.exit(main())
