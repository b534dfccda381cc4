"""Spreading a batch of seeds over the host's CPU cores.

XLA runs one vmapped program on one core, so the engine splits the seeds into one shard per
device with `jax.shard_map` (every shard runs its own loops, with no cross-device traffic).
On a CPU host the devices must be made before JAX starts its backend:
`use_host_cores()` asks XLA for one CPU device per core.
"""

from __future__ import annotations

import os

import jax

from jaxcur.core.checks import host_cores

FLAG = "--xla_force_host_platform_device_count"
# Single-threaded Eigen kernels (matmuls, convolutions) inside XLA:CPU. XLA has no flag for
# the size of its intra-op thread pool; the CPU device count bounds how many device programs
# run at once. An unknown flag in XLA_FLAGS aborts the process, so any flag added here must
# be checked against the installed jaxlib (tests/apps/test_sweeps.py runs it).
THREAD_FLAGS = ("--xla_cpu_multi_thread_eigen=false",)


def use_host_cores(count: int | None = None, single_thread: bool = False) -> None:
    """Makes `count` CPU devices (default: one per core this process may use, `host_cores`)
    unless XLA_FLAGS already says how many, and with `single_thread` adds THREAD_FLAGS to
    XLA_FLAGS (each unless XLA_FLAGS already sets a flag of that name). Call it before any JAX
    computation; later it has no effect on this process."""
    flags = os.environ.get("XLA_FLAGS", "")
    if FLAG not in flags:
        count = host_cores() if count is None else count
        os.environ["XLA_FLAGS"] = flags = f"{flags} {FLAG}={count}".strip()
    if single_thread:
        split = flags.split()
        names = {flag.split("=")[0] for flag in split}
        split += [flag for flag in THREAD_FLAGS if flag.split("=")[0] not in names]
        os.environ["XLA_FLAGS"] = " ".join(split)


def seed_devices() -> list[jax.Device]:
    """The devices a batch of seeds is spread over: every device of the default backend."""
    return jax.devices()
