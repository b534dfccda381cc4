"""What the argparse entry points (jaxcur-aggregate, jaxcur-figures, jaxcur-compare) share:
the parser, argument types and the error exit.

Kept free of heavy imports, so a usage error is reported at once.
"""

from __future__ import annotations

import argparse
import sys


def argument_parser(prog: str, doc: str | None) -> argparse.ArgumentParser:
    """The entry point's parser: named `prog` (its console script, as in usage lines and the
    provenance it records) and described by the first line of its module docstring `doc`."""
    return argparse.ArgumentParser(prog=prog, description=(doc or "").splitlines()[0])


def fail(message: str) -> int:
    """Prints `error: message` to stderr; returns the exit code 2 (bad input, nothing done)."""
    print(f"error: {message}", file=sys.stderr)
    return 2


def positive_int(text: str) -> int:
    """An argparse type: an integer >= 1, or a message naming the bad value."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: expected an integer >= 1")
    return value
