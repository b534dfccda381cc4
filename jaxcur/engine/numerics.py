"""Numerics are checked, not hoped for: host-side checks of a batch run's results.

Three checks, run by `experiment.run_batch` at the end of every chunk (NumPy only, on the
host, in float64):

- `check_reward`: every reward table a seed planned on was finite (the engine keeps, per
  seed, the first step where it was not; a signal of one's own is the usual cause).
- `check_finite`: every metric (distance, margin error) is finite.
- `check_precision`: the RLS inverse A_s^-1 kept by Sherman-Morrison is still an inverse.
  A_s is not stored, but it is exactly reconstructable from the transition counts
  (SPEC §2): every step updates the predictor of height s with x_a and counts n[s, a] once,
  so A_s = alpha I + sum_a n[s, a] x_a x_a^T (`rls_matrix`). The check computes
  max |A_s A_s^-1 - I| (`inverse_residual`) and fails above `TOLERANCE`.

The static part is `core.params.alpha_range`, which `core.params.check_alpha` refuses
configs by: the alphas whose prior A^-1 = I/alpha and Sherman-Morrison products ~1/alpha^2
stay in the dtype's normal range.

TOLERANCE from measurement: curiosity, 500 seeds x 2000 steps, chunks of 250, defaults
otherwise, on CPU. "residual": the max over seeds, heights and chunk ends. "exact": the
distance of the float32 run's own trajectory recomputed in float64 (w = solve(A, b), A from
the counts, b kept exactly), so free of sampling noise; "off": seeds whose distance is off
by more than 1% at some chunk end. The last column is a separate float64 run (mean +- s.e.):
float32 and float64 draw different random numbers, so those two means differ by sampling
noise (~2-4%, within 2 s.e. for alpha >= 1e-3) and cannot resolve a 1% error themselves.

    alpha  residual f32  f64      distance f32  exact  error   off  | f64 run
    1e-6   146           2.4e-7   1504          5.887  +25455%  500  | 5.10 +- 0.09
    1e-5   19.6                   55.6          4.939  +1026%   500  |
    1e-4   7.94          3.7e-9   6.662         4.886  +36.3%   499  | 5.12 +- 0.09
    3e-4   3.06                   5.106         4.861  +5.0%    421  |
    1e-3   2.58          4.4e-10  5.010         4.886  +2.55%   247  | 5.11 +- 0.08
    3e-3   0.527                  4.872         4.851  +0.44%   43   |
    1e-2   0.265         3.5e-11  4.963         4.958  +0.10%   4    | 5.05 +- 0.08
    0.1    9.9e-3        2.9e-12  4.865         4.865  +0.00%   0    | 5.02 +- 0.08
    1      2.3e-4        3.3e-13  4.887         4.887  +0.00%   0    | 5.07 +- 0.08
    10     2.1e-5        2.2e-14  6.139         6.139  +0.00%   0    | 6.33 +- 0.08
    100    2.4e-6        5.6e-15  12.457        12.457 -0.00%   0    | 12.53 +- 0.09
    1e4    1.7e-5        5.1e-15  18.327        18.327 -0.00%   0    | 18.42 +- 0.10

TOLERANCE = 1 (A A^-1 off the identity by as much as the identity itself) passes every
alpha whose float32 mean distance is within 1% of exact (>= 3e-3, residual <= 0.53) and
stops every one that is not (<= 1e-3, residual >= 2.6); float64 stays below 2.5e-7. The
residual grows with the steps (alpha 1: 1.2e-5 after 250 steps, 2.3e-4 after 2000).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike

from jaxcur.core.constants import N_ACTIONS

SeedIds = Sequence[int] | np.ndarray | None  # the batch's seed indices; None = 0..n-1

TOLERANCE = 1.0  # max |A A^-1 - I| allowed; see the module docstring for the measurement


class NumericsError(ValueError):
    """A run's numbers are not to be trusted (non-finite, or the RLS inverse lost precision)."""


def features() -> np.ndarray:
    """x_a = onehot(a, 6) ++ [1] for every action, [6, 7] float64 (as `world.features`)."""
    return np.hstack([np.eye(N_ACTIONS), np.ones((N_ACTIONS, 1))])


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


def rls_matrix(counts: np.ndarray, alpha: ArrayLike) -> np.ndarray:
    """A_s = alpha I + sum_a n[s, a] x_a x_a^T for every placement height, in float64.

    Args:
      counts: n [..., N+1, 6] (the transition model's counts; row N, the full stack, has
        no predictor and is dropped).
      alpha: broadcastable to counts.shape[:-2].

    Returns:
      [..., N, 7, 7].
    """
    x = features()
    n = np.asarray(counts, np.float64)[..., :-1, :]
    alpha = np.asarray(alpha, np.float64)[..., None, None, None]
    return alpha * np.eye(x.shape[1]) + np.einsum("...a,ai,aj->...ij", n, x, x)


def inverse_residual(a_inv: np.ndarray, counts: np.ndarray, alpha: ArrayLike) -> np.ndarray:
    """max_ij |A_s A_s^-1 - I| per predictor, in float64: [..., N].

    Args:
      a_inv: the kept inverses [..., N, 7, 7], any float dtype.
      counts: n [..., N+1, 6].
      alpha: broadcastable to counts.shape[:-2].
    """
    a_inv = np.asarray(a_inv, np.float64)
    n = np.asarray(counts, np.float64)[..., :-1, :, None]  # [..., N, 6, 1]
    alpha = np.asarray(alpha, np.float64)[..., None, None, None]
    # rls_matrix(counts, alpha) @ a_inv without the matmul: sum_a n_a x_a x_a^T has
    # diag(n) in the action block, n in the bias row and column and sum(n) in the corner,
    # so its product with M has rows n_a (M[a] + M[6]), and their sum in the bias row.
    rows = n * (a_inv[..., :N_ACTIONS, :] + a_inv[..., N_ACTIONS:, :])
    eye = np.eye(N_ACTIONS + 1)
    top = alpha * a_inv[..., :N_ACTIONS, :] + rows - eye[:N_ACTIONS]  # action rows
    bias = alpha[..., 0] * a_inv[..., N_ACTIONS, :] + rows.sum(axis=-2) - eye[N_ACTIONS]
    residual = np.maximum(np.abs(top).max(axis=(-2, -1)), np.abs(bias).max(axis=-1))
    return np.where(np.isfinite(residual), residual, np.inf)


def check_precision(
    method: str,
    a_inv: np.ndarray,
    counts: np.ndarray,
    alpha: ArrayLike,
    dtype: str,
    step: int,
    seed_ids: SeedIds = None,
    tolerance: float = TOLERANCE,
) -> None:
    """Raises NumericsError if some A_s^-1 is no longer the inverse of A_s within tolerance.

    Args:
      method: the method run, for the message.
      a_inv: [seeds, N, 7, 7].
      counts: [seeds, N+1, 6].
      alpha: the seeds' alpha, a scalar or one per seed.
      dtype: the run's dtype, for the message.
      step: the steps done, for the message.
      seed_ids: the seed of each row (default 0..seeds-1).
      tolerance: the largest max |A A^-1 - I| allowed.
    """
    alpha = _per_seed(alpha, len(a_inv))
    residual = inverse_residual(a_inv, counts, alpha)
    if not (residual > tolerance).any():
        return
    seed, height = np.unravel_index(np.argmax(residual), residual.shape)
    raise NumericsError(
        f"{method}: the RLS inverse A^-1 lost precision (max |A·A^-1 - I| = "
        f"{residual[seed, height]:.3g} > {tolerance:g} at seed {_seed_name(seed_ids, int(seed))}, "
        f"height {height}, step {step}) with {settings(alpha[seed], dtype)}: {_advice(dtype)}"
    )
