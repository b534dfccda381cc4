"""The validation kit: every config check names the key, the bad value and what is allowed.

Every check runs when a config is built, so a bad value stops the program before any
work starts.
"""

from __future__ import annotations

import math
import numbers
import os
from typing import Any, NoReturn

import numpy as np

# jax.random.key(seed) keeps a seed's low 32 bits (all 64 under jax_enable_x64): a base seed
# from 2**32 on would be another seed's stream in float32, and differ in float64
SEEDS = 2**32


class ConfigError(ValueError):
    """A config value is out of range or of the wrong kind; `allowed` is what `fail` said is
    allowed (None where the error came from elsewhere), for a caller that names the key its
    own way."""

    def __init__(self, message: str, allowed: str | None = None) -> None:
        super().__init__(message)
        self.allowed = allowed


def fail(key: str, value: Any, allowed: str) -> NoReturn:
    """Raises ConfigError naming `key`, the bad `value` and what is `allowed`; a tuple is
    shown as the list it was written as (`from_mapping` makes lists tuples)."""
    if isinstance(value, tuple):
        value = list(value)
    raise ConfigError(f"{key}={value!r} is not allowed: {allowed}", allowed)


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


def check_seed(key: str, value: Any) -> None:
    """Raises ConfigError unless `value` is a base seed that `jax.random.key` holds whole:
    an integer in [0, SEEDS)."""
    if not is_int(value) or not 0 <= value < SEEDS:
        fail(
            key,
            value,
            f"expected an integer in [0, {SEEDS - 1}] (jax.random.key keeps a seed's low "
            "32 bits: a larger one would repeat another seed's draws)",
        )


def check_unique(key: str, values: Any) -> None:
    """Raises ConfigError naming the first value listed more than once in `values`."""
    seen: list[Any] = []
    for value in values:
        if value in seen:
            fail(
                key,
                values,
                f"expected each value at most once ({value!r} is listed more than once)",
            )
        seen.append(value)


def host_cores() -> int:
    """The CPUs this process may run on (its affinity where the OS has one, else every CPU)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def check_real(key: str, value: Any) -> None:
    """Raises ConfigError unless `value` is a finite number."""
    if not is_real(value):
        fail(key, value, "expected a finite number")


def check_bool(key: str, value: Any) -> None:
    """Raises ConfigError unless `value` is exactly True or False (not 1, 'yes' or 'maybe')."""
    if not isinstance(value, bool):
        fail(key, value, "expected true or false")
