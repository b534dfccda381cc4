"""The validation kit: every config check names the key, the bad value and what is allowed.

Every check runs when a config is built, so a bad value stops the program before any
work starts.
"""

from __future__ import annotations

import math
import numbers
from typing import Any, NoReturn

import numpy as np


class ConfigError(ValueError):
    """A config value is out of range or of the wrong kind."""


def fail(key: str, value: Any, allowed: str) -> NoReturn:
    """Raises ConfigError naming `key`, the bad `value` and what is `allowed`; a tuple is
    shown as the list it was written as (`from_mapping` makes lists tuples)."""
    if isinstance(value, tuple):
        value = list(value)
    raise ConfigError(f"{key}={value!r} is not allowed: {allowed}")


def is_int(value: Any) -> bool:
    """Whether `value` is an integer, Python's or NumPy's (a bool is not)."""
    return not isinstance(value, (bool, np.bool_)) and isinstance(value, numbers.Integral)


def is_real(value: Any) -> bool:
    """Whether `value` is a finite integer or float, Python's or NumPy's (a bool is not)."""
    return (
        not isinstance(value, (bool, np.bool_))
        and isinstance(value, numbers.Real)
        and math.isfinite(value)
    )


def check_int(key: str, value: Any, minimum: int) -> None:
    """Raises ConfigError unless `value` is an integer >= `minimum`."""
    if not is_int(value):
        fail(key, value, f"expected an integer >= {minimum}")
    if value < minimum:
        fail(key, value, f"expected an integer >= {minimum}")


def check_real(key: str, value: Any) -> None:
    """Raises ConfigError unless `value` is a finite number."""
    if not is_real(value):
        fail(key, value, "expected a finite number")


def check_bool(key: str, value: Any) -> None:
    """Raises ConfigError unless `value` is exactly True or False (not 1, 'yes' or 'maybe')."""
    if not isinstance(value, bool):
        fail(key, value, "expected true or false")
