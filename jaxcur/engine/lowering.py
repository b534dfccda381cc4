"""How the engine's random draws are compiled on CPU: Threefry's 20 rounds unrolled.

JAX lowers its Threefry-2x32 hash (the generator behind every `jax.random` draw) to a rolled
loop of 5 iterations on CPU, and unrolled everywhere else. The engine draws in several small
calls per program (the seed keys, the true models, every step's noise), and on XLA:CPU each
rolled loop is a `while` with its own kernels: measured on this 2-core machine, the `init`
program of one method compiled in 2.8-4.0 s rolled and 1.3-1.8 s unrolled, with the
program's run time unchanged (docs/performance.md). The hash is integer arithmetic, so the
draws are the same bits either way (tests/engine/test_lowering.py checks them against a NumPy
Threefry and against a process that keeps JAX's default).

`unroll_threefry()` registers JAX's own unrolled lowering for the CPU platform. It uses JAX
internals (`jax._src`); where they are not there (another JAX version), it leaves JAX's
default and says so once in the log, since it changes how long a compile takes, never a
result.
"""

from __future__ import annotations

import logging

log = logging.getLogger(__name__)

_state = {"done": False}


def unroll_threefry() -> bool:
    """Makes XLA:CPU compile Threefry unrolled (idempotent); True if it now does.

    Call it before the programs are compiled; programs already compiled keep their lowering.
    """
    if _state["done"]:
        return True
    try:
        from jax._src.interpreters import mlir
        from jax._src.random import threefry2x32 as threefry

        rule = threefry._threefry2x32_lowering_rule  # JAX's lowering for non-CPU platforms
        mlir.register_lowering(threefry.threefry2x32_p, rule, platform="cpu")
    except (ImportError, AttributeError) as error:  # another JAX: keep its default
        log.info("Threefry keeps JAX's rolled CPU lowering (%s)", error)
        return False
    _state["done"] = True
    return True
