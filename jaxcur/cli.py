"""What the argparse entry points in `experiments/` share: argument types and the error exit.

Kept free of heavy imports, so a usage error is reported at once.
"""

from __future__ import annotations

import argparse
import sys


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
