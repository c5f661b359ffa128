"""Argument helpers shared by every sub-command."""

from __future__ import annotations

import argparse
import sys
from typing import NoReturn


class OneLineParser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one clear line on stderr and exit code 2."""

    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def fail(prog: str, message: str, code: int = 2) -> int:
    """Print one error line for ``prog`` and return the exit code to use."""
    sys.stderr.write(f"{prog}: error: {message}\n")
    return code
