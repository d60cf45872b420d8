"""argparse pieces shared by every command line of the project: one-line errors (exit status 2) and help that shows defaults."""

from __future__ import annotations

import argparse
from typing import NoReturn


class DefaultsFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows every default; an option whose default depends on others says so in its own help."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        return action.help if action.default is None else super()._get_help_string(action)


class OneLineParser(argparse.ArgumentParser):
    """argparse with the house's one-line errors: ``prog: error: …`` on stderr, exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")
