"""Intrinsic-reward signals behind one interface (SPEC §2, §5): `jaxcur.core.signals.base`.

Importing this package registers the built-in signals, in this order: the paper's
baselines and signal, then the classic signals of SPEC §5.
"""

import importlib

from jaxcur.core.signals.base import (
    Context,
    Empty,
    Entry,
    Learner,
    Observed,
    Signal,
    Transition,
    check,
    expected,
    get,
    load,
    names,
    observed,
    pair_mask,
    register,
    sources,
    with_absorbing_row,
    with_sources,
)

for _module in ("baselines", "curiosity", "info_gain", "kl", "error_reduction", "count"):
    importlib.import_module(f"jaxcur.core.signals.{_module}")
importlib.import_module("jaxcur.core.signals.true_progress")

BUILTIN = names()  # the built-in signals, in the order docs/signals.md's method table lists them

__all__ = [
    "BUILTIN",
    "Context",
    "Empty",
    "Entry",
    "Learner",
    "Observed",
    "Signal",
    "Transition",
    "check",
    "expected",
    "get",
    "load",
    "names",
    "observed",
    "pair_mask",
    "register",
    "sources",
    "with_absorbing_row",
    "with_sources",
]
