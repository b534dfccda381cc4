"""Numerics are checked, not hoped for: host-side checks of a batch run's results.

Three checks, run by `experiment.run_batch` at the end of every chunk (NumPy only, on the
host):

- `check_reward`: every reward table a seed planned on was finite (the engine keeps, per
  seed, the first step where it was not; a signal of one's own is the usual cause).
- `check_finite`: every metric (distance, margin error) is finite.
- `check_counts`: every predictor's counts are below the dtype's exact-integer limit
  (`core.params.exact_count_limit`, 2^24 in float32; `core.params.check_steps` refuses a
  config whose steps could reach it). The predictors are kept as counts and label sums
  (`core.rls.RLSCounts`, SPEC §2), integers, and everything else is a closed form of them
  with no cancelling term, so nothing accumulates rounding from step to step: the one way
  to lose precision is a count past that limit.

The static part is `core.params.alpha_range`, which `core.params.check_alpha` refuses
configs by.

The predictors were kept before as A^-1 updated by Sherman-Morrison, and float32 then lost
precision at a small alpha: curiosity, 500 seeds x 2000 steps, the float32 mean distance was
1504 where the same trajectories' exact distance was 5.887 at alpha = 1e-6 (+36% at 1e-4,
+2.6% at 1e-3). A residual check stopped those runs. The closed forms are within 1e-6 of
exact at every alpha from 1e-12 to 1e4 (`experiments/precision.py`, docs/design.md).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike

from jaxcur.core.params import exact_count_limit

SeedIds = Sequence[int] | np.ndarray | None  # the batch's seed indices; None = 0..n-1


class NumericsError(ValueError):
    """A run's numbers are not to be trusted (non-finite, or counts past what the dtype holds
    exactly)."""


def settings(alpha: ArrayLike, dtype: str) -> str:
    """The settings a numerical failure depends on, as config overrides."""
    return f"agent.alpha={float(np.asarray(alpha)):.6g}, dtype={dtype}"


def _advice(dtype: str) -> str:
    if dtype == "float64":
        return "rerun with a larger agent.alpha"
    return "rerun with dtype=float64 or a larger agent.alpha"


def _per_seed(alpha: ArrayLike, n_seeds: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(alpha, np.float64), (n_seeds,))


def _seed_name(seed_ids: SeedIds, index: int) -> int:
    return index if seed_ids is None else int(seed_ids[index])


def check_finite(
    method: str,
    metrics: Mapping[str, np.ndarray],
    alpha: ArrayLike,
    dtype: str,
    seed_ids: SeedIds = None,
    first_step: int = 0,
) -> None:
    """Raises NumericsError at the first non-finite metric (earliest step, then seed).

    Args:
      method: the method run, for the message.
      metrics: name -> values [seeds, steps], steps numbered from `first_step`.
      alpha: the seeds' alpha, a scalar or one per seed.
      dtype: the run's dtype, for the message.
      seed_ids: the seed of each row (default 0..seeds-1).
      first_step: the step of column 0 (0: the initial metrics).
    """
    bad = None  # (step, seed, name, value) of the earliest non-finite value
    for name, values in metrics.items():
        finite = np.isfinite(values)
        if finite.all():
            continue
        step = int(np.argmax(~finite.all(axis=0)))
        seed = int(np.argmax(~finite[:, step]))
        if bad is None or (step, seed) < bad[:2]:
            bad = (step, seed, name, values[seed, step])
    if bad is None:
        return
    step, seed, name, value = bad
    alpha = _per_seed(alpha, len(next(iter(metrics.values()))))[seed]
    raise NumericsError(
        f"{method}: {name}={value} at seed {_seed_name(seed_ids, seed)}, step "
        f"{first_step + step} with {settings(alpha, dtype)}: {_advice(dtype)}"
    )


def check_reward(method: str, first_bad: np.ndarray, seed_ids: SeedIds = None) -> None:
    """Raises NumericsError if a seed planned on a reward table with a non-finite entry.

    Args:
      first_bad: per seed, the first step (from 1) whose reward table was not finite, or -1.
    """
    bad = np.flatnonzero(np.asarray(first_bad) >= 0)
    if not bad.size:
        return
    seed = int(bad[np.argmin(np.asarray(first_bad)[bad])])
    raise NumericsError(
        f"{method}: the reward table of signal {method!r} held a non-finite value at seed "
        f"{_seed_name(seed_ids, seed)}, step {int(first_bad[seed])}: the planner cannot act "
        "on it; a signal's table must be finite for every pair (NaN or inf from its own "
        "state or from the learner)"
    )


def check_counts(
    method: str, counts: np.ndarray, dtype: str, step: int, seed_ids: SeedIds = None
) -> None:
    """Raises NumericsError once some predictor's count of tries reaches
    `exact_count_limit(dtype)`: from there its counts and label sums round, and the closed
    forms built on them (`core.rls.RLSCounts`) are no longer exact.

    Args:
      method: the method run, for the message.
      counts: the predictors' counts n_a, [seeds, N, 6], in the run's float dtype.
      dtype: the run's dtype.
      step: the steps done, for the message.
      seed_ids: the seed of each row (default 0..seeds-1).
    """
    limit = exact_count_limit(dtype)
    counts = np.asarray(counts, np.float64)
    if not counts.size or counts.max() < limit:
        return
    seed, height, action = np.unravel_index(np.argmax(counts), counts.shape)
    advice = "" if dtype == "float64" else ": rerun with dtype=float64 or fewer steps"
    raise NumericsError(
        f"{method}: the predictor of height {height} at seed "
        f"{_seed_name(seed_ids, int(seed))} has tried action {action} {counts.max():.0f} "
        f"times by step {step}, and {dtype} holds counts exactly only below {limit}"
        f"{advice}"
    )
