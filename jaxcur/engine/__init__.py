"""The batch engine: `make_run` and `run_batch` (jit(vmap) over seeds, in chunks), the
vectorized sweep, the numerics checks, CPU devices, the compile cache and lowering rules."""
