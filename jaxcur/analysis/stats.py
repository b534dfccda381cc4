"""Statistics over seeds: the one definition of every interval the project reports.

Two kinds of interval, each defined once here:

- `normal_interval`: mean ± z·sd/√n, the cheap band every fig5 run writes into curves.csv.
- `bootstrap`: the percentile bootstrap over seeds (`scipy.stats.bootstrap`), the method of
  rliable (Agarwal et al., "Deep RL at the Edge of the Statistical Precipice", NeurIPS 2021).
  Each method's seeds are resampled on their own (the stratified bootstrap with one task);
  two methods whose seeds share a true model are resampled jointly (`paired=True`), which
  keeps the correlation between them, so their difference gets the narrower interval it has.

On top of it, rliable's aggregates: the mean and the interquartile mean (`iqm`, the mean of
the middle 50%), the probability of improvement (`probability_of_improvement`), performance
profiles (`profile`), and the steps a seed takes to reach a threshold (`steps_to_reach`).
Every metric here is lower-is-better (distance, margin error): "improvement" means lower.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from types import ModuleType
from typing import NamedTuple, cast

import numpy as np
import pandas as pd

CONFIDENCE = 0.95
Z_95 = 1.959963984540054  # two-sided 95% normal quantile
RESAMPLES = 2000  # bootstrap resamples (rliable's figures use 2000 for curves)
BATCH_ELEMENTS = 20_000_000  # resampled values held at once (~160 MB of float64)
trapezoid = np.trapezoid


def _scipy_stats() -> ModuleType:
    """scipy.stats, imported on first use: it takes about 2 s to import, and the main job
    (jaxcur-fig5) only draws normal intervals, which need none of it."""
    from scipy import stats

    return stats


class Interval(NamedTuple):
    """A point estimate and its 95% interval (arrays of one shape, or floats)."""

    point: np.ndarray
    lo: np.ndarray
    hi: np.ndarray


def mean(values: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean(values, axis=axis)


def iqm(values: np.ndarray, axis: int = -1) -> np.ndarray:
    """Interquartile mean: the mean of the middle 50% of the values (25% trimmed each side;
    `scipy.stats.trim_mean`, as rliable's `aggregate_iqm`)."""
    return _scipy_stats().trim_mean(values, 0.25, axis=axis)


STATISTICS: dict[str, Callable[..., np.ndarray]] = {"mean": mean, "iqm": iqm}


def _finite(name: str, values: np.ndarray) -> np.ndarray:
    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 0 or values.shape[0] == 0:
        raise ValueError(f"{name}: no seeds (shape {values.shape})")
    if not np.isfinite(values).all():
        bad = np.argwhere(~np.isfinite(values))[0]
        raise ValueError(f"{name}: a non-finite value {values[tuple(bad)]} at index {bad.tolist()}")
    return values


def normal_interval(values: np.ndarray) -> Interval:
    """Mean over axis 0 (seeds) and its 95% normal interval, mean ± z·sd/√n (ddof 1).

    With one seed the interval is undefined: its bounds are NaN (the caller warns).
    """
    values = np.asarray(values, dtype=np.float64)
    centre = values.mean(axis=0)
    n = values.shape[0]
    sd = values.std(axis=0, ddof=1) if n > 1 else np.full_like(centre, np.nan)
    half = Z_95 * sd / np.sqrt(n)
    return Interval(centre, centre - half, centre + half)


def bootstrap(
    samples: Sequence[np.ndarray],
    statistic: Callable[..., np.ndarray],
    *,
    paired: bool = False,
    resamples: int = RESAMPLES,
    seed: int = 0,
) -> Interval:
    """`statistic(*samples)` and its 95% percentile-bootstrap interval over seeds.

    Args:
      samples: arrays with the seeds on axis 0 and any trailing axes (steps, thresholds);
        the statistic is computed along the seeds, independently for every trailing index.
      statistic: `f(*samples, axis=-1)`, vectorized (e.g. `mean`, `iqm`).
      paired: resample one set of seed indices for every sample (their seeds correspond:
        seed i shares its true model); otherwise each sample is resampled on its own.
      resamples: bootstrap resamples; seed: the resampling's seed (the interval is a
        deterministic function of the data, resamples and seed).

    Raises:
      ValueError: a sample is empty or holds a non-finite value; paired samples differ in
        their number of seeds.
    """
    samples = [_finite(f"sample {i}", sample) for i, sample in enumerate(samples)]
    if resamples < 1:
        raise ValueError(f"resamples={resamples} is not allowed: expected an integer >= 1")
    if paired and len({sample.shape[0] for sample in samples}) > 1:
        shapes = [sample.shape[0] for sample in samples]
        raise ValueError(f"paired samples must have the same seeds, got {shapes} seeds")
    point = np.asarray(statistic(*(np.moveaxis(s, 0, -1) for s in samples), axis=-1))
    size = max(int(np.prod(sample.shape)) for sample in samples)
    if all(sample.shape[0] < 2 for sample in samples):
        nan = np.full_like(point, np.nan, dtype=np.float64)
        return Interval(point, nan, nan.copy())
    scipy_stats = _scipy_stats()
    with warnings.catch_warnings():
        # a constant statistic (step 0, where every seed starts alike) has a zero-width
        # interval; scipy warns about it, and it is right
        warnings.simplefilter("ignore", scipy_stats.DegenerateDataWarning)
        result = scipy_stats.bootstrap(
            samples,
            statistic,
            n_resamples=resamples,
            batch=max(1, BATCH_ELEMENTS // size),
            vectorized=True,
            paired=paired,
            axis=0,
            confidence_level=CONFIDENCE,
            method="percentile",
            random_state=np.random.default_rng(seed),
        )
    interval = result.confidence_interval
    return Interval(point, np.asarray(interval.low), np.asarray(interval.high))


def difference(
    x: np.ndarray,
    y: np.ndarray,
    statistic: str = "mean",
    *,
    paired: bool,
    resamples: int = RESAMPLES,
    seed: int = 0,
) -> Interval:
    """`statistic(x) - statistic(y)` (x, y: [seeds, ...]) with its bootstrap interval.

    Paired (seed i of x and of y share a true model), the mean difference is the mean of the
    per-seed differences, and the seeds are resampled jointly; unpaired, each side on its own.
    Negative: x is lower (ahead, for distance and margin error).
    """
    stat = STATISTICS[statistic]

    def diff(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
        return stat(a, axis=axis) - stat(b, axis=axis)

    return bootstrap([x, y], diff, paired=paired, resamples=resamples, seed=seed)


def _p_lower(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
    """P(X < Y) + P(X = Y)/2 over all pairs of entries along `axis` (Mann-Whitney U / nm)."""
    x, y = np.moveaxis(x, axis, -1), np.moveaxis(y, axis, -1)
    n, m = x.shape[-1], y.shape[-1]
    ranks = _scipy_stats().rankdata(np.concatenate([x, y], axis=-1), axis=-1)
    u_y = ranks[..., n:].sum(axis=-1) - m * (m + 1) / 2  # pairs with y > x, ties count 1/2
    return u_y / (n * m)


def probability_of_improvement(
    x: np.ndarray, y: np.ndarray, *, paired: bool, resamples: int = RESAMPLES, seed: int = 0
) -> Interval:
    """rliable's probability of improvement of x over y, P(X < Y) (lower is better): the
    chance that a seed of x ends below a seed of y, ties counting half, with its interval."""
    return bootstrap([x, y], _p_lower, paired=paired, resamples=resamples, seed=seed)


def profile(
    values: np.ndarray, taus: np.ndarray, *, resamples: int = RESAMPLES, seed: int = 0
) -> Interval:
    """Performance profile (rliable's score distribution, for lower-is-better): the share of
    seeds whose value is at most tau, for each tau, with its bootstrap band. Returns [taus]."""
    values = _finite("profile", values)
    below = (values[:, None] <= np.asarray(taus, np.float64)[None, :]).astype(np.float64)
    return bootstrap([below], mean, resamples=resamples, seed=seed)


def steps_to_reach(curves: np.ndarray, steps: np.ndarray, threshold: float) -> np.ndarray:
    """Per seed, the first step whose value is <= threshold; `steps[-1] + 1` (censored: not
    within the run) where it never is. curves: [seeds, len(steps)]."""
    curves = np.asarray(curves)
    steps = np.asarray(steps)
    reached = curves <= threshold
    first = np.argmax(reached, axis=1)
    return np.where(reached.any(axis=1), steps[first], steps[-1] + 1)


def auc(values: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """Trapezoidal area under each seed's curve over `steps` (values: [seeds, steps])."""
    area = trapezoid(np.asarray(values, np.float64), np.asarray(steps, np.float64), axis=-1)
    return cast(np.ndarray, area)  # a float64 for one curve


def stage_shares(metrics: pd.DataFrame, n_blocks: int, window: int = 1) -> pd.DataFrame:
    """Share of placements at each height per method and step, over seeds (paper Fig. 6).

    Args:
      metrics: columns method, step, state (one row per seed and step).
      n_blocks: N; the placement heights are 0..N-1.
      window: width of a centered rolling mean along the steps of each method (1: none).

    Returns:
      Columns method, step and h0..h{N-1}; each row's shares sum to 1.
    """
    if window < 1:
        raise ValueError(f"window={window} is not allowed: expected an integer >= 1")
    heights = [f"h{h}" for h in range(n_blocks)]
    states = metrics["state"].to_numpy()
    if len(states) and (states.min() < 0 or states.max() >= n_blocks):
        raise ValueError(
            f"states range over {states.min()}..{states.max()}, outside 0..{n_blocks - 1}"
            f" for n_blocks={n_blocks}"
        )
    frames = []
    names = metrics["method"].astype(str)
    for method in pd.unique(names):
        rows = metrics[names == method]
        counts = pd.crosstab(rows["step"].to_numpy(), rows["state"].to_numpy())
        counts = counts.reindex(columns=range(n_blocks), fill_value=0).sort_index()
        shares = counts.div(counts.sum(axis=1), axis=0)
        if window > 1:
            shares = shares.rolling(window, center=True, min_periods=1).mean()
        shares.columns = heights
        frame = pd.DataFrame({"method": method, "step": shares.index.astype(int)})
        frames.append(pd.concat([frame, shares.reset_index(drop=True)], axis=1))
    if not frames:
        return pd.DataFrame(columns=["method", "step", *heights])
    return pd.concat(frames, ignore_index=True)


def stage_bands(
    states: np.ndarray,
    n_blocks: int,
    window: int = 1,
    keep: np.ndarray | None = None,
    *,
    resamples: int = RESAMPLES,
    seed: int = 0,
) -> dict[int, Interval]:
    """Share of seeds placing at each height per step, with bootstrap bands over seeds.

    states: [seeds, steps], the height placed upon. A window > 1 first smooths each seed's
    indicator with a centred rolling mean (as `stage_shares`); `keep` (a boolean mask over
    the steps) then picks the steps the bands are computed at. Returns
    {height: Interval[kept steps]}.
    """
    states = np.asarray(states)
    bands = {}
    for height in range(n_blocks):
        share = (states == height).astype(np.float64)
        if window > 1:
            share = pd.DataFrame(share.T).rolling(window, center=True, min_periods=1).mean()
            share = share.to_numpy().T
        if keep is not None:
            share = share[:, keep]
        bands[height] = bootstrap([share], mean, resamples=resamples, seed=seed)
    return bands
