"""The model's constants (paper §III-A, SPEC §1-§3)."""

from __future__ import annotations

METHODS = ("random", "optimistic", "curiosity")  # the paper's Fig. 5, the default methods
REWARDS = ("expected", "observed")
DTYPES = ("float32", "float64")
N_ACTIONS = 6  # paper §III-A: actions 0..5, the number of on-bits of the 5 features
# the metrics of every step (SPEC §3) that have a curve (curves.csv), lower = better; each
# must stay finite (`numerics.check_finite`)
CURVE_METRICS = ("distance", "margin_error")
TIE_TOLERANCE = 1e-6  # Q values this close are tied (SPEC §2 "Selection")
# The random stream's version (SPEC §1 "Random stream"; `jaxcur.core.sampling`), in every
# run's identity and meta.json: a result of another stream is never taken for a current one.
STREAM = 2
# The largest world.n_blocks. The engine unrolls loops over heights, so the compile time of
# run_batch grows with N: measured compile + first chunk (curiosity, 8 seeds, 100 steps, a
# 2-core host) 15 s at N=8, 27 s at 12, 45 s at 16, 86 s at 24, 280-410 s at 32.
MAX_BLOCKS = 16
