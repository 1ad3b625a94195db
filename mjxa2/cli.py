"""What every command line here shares: bad input ends the program with exit code 2 and one
line that names the problem (and the valid choices), before anything is compiled."""

from __future__ import annotations

import argparse
import sys


class Parser(argparse.ArgumentParser):
    """``argparse`` whose errors are one line and exit code 2."""

    def error(self, message):
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        sys.exit(2)


def fail(prog: str, message: str):
    """Exit with code 2 and ``PROG: error: MESSAGE``."""
    sys.stderr.write(f"{prog}: error: {message}\n")
    sys.exit(2)
