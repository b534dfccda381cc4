"""Statistics over seeds: the one definition of every interval the project reports.

Two kinds of interval, each defined once here:

- `normal_interval`: mean ± z·sd/√n, the cheap band every fig5 run writes into curves.csv.
- `bootstrap`: the percentile bootstrap over seeds, vectorized (the mean of every resample
  is one matrix product of resample counts with the data; from the same seed it draws the
  resamples `scipy.stats.bootstrap` draws, and gives its percentile interval), the method of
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

import functools
from collections.abc import Callable, Sequence
from typing import NamedTuple, cast

import numpy as np
import pandas as pd

CONFIDENCE = 0.95
Z_95 = 1.959963984540054  # two-sided 95% normal quantile
_TAIL = 100 * (1 - CONFIDENCE) / 2
PERCENTS = (_TAIL, 100 - _TAIL)  # the percentile interval's bounds
RESAMPLES = 2000  # bootstrap resamples (rliable's figures use 2000 for curves)
BATCH_ELEMENTS = 20_000_000  # resampled values held at once (~160 MB of float64)
trapezoid = np.trapezoid


class Interval(NamedTuple):
    """A point estimate and its 95% interval (arrays of one shape, or floats)."""

    point: np.ndarray
    lo: np.ndarray
    hi: np.ndarray


def mean(values: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean(values, axis=axis)


def iqm(values: np.ndarray, axis: int = -1) -> np.ndarray:
    """Interquartile mean: the mean of the middle 50% of the values, int(n/4) trimmed each
    side (rliable's `aggregate_iqm`, `scipy.stats.trim_mean(values, 0.25)`, computed as it
    computes it: a partition, then the mean of the middle)."""
    values = np.moveaxis(np.asarray(values), axis, -1)
    n = values.shape[-1]
    cut = int(0.25 * n)
    middle = np.partition(values, (cut, n - cut - 1), axis=-1)[..., cut : n - cut]
    return np.mean(middle, axis=-1)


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


@functools.lru_cache(maxsize=8)
def _draw(n_seeds: tuple[int, ...], paired: bool, resamples: int, seed: int) -> tuple:
    """`resample_counts`, read-only, kept for the next statistic of the same seeds: a
    comparison bootstraps many statistics of the same groups with one seed."""
    rng = np.random.default_rng(seed)
    if paired:
        drawn = [rng.integers(0, n_seeds[0], (resamples, n_seeds[0]))] * len(n_seeds)
    else:
        drawn = [rng.integers(0, n, (resamples, n)) for n in n_seeds]
    counts = []
    for index, n in zip(drawn, n_seeds, strict=True):
        offsets = index + n * np.arange(resamples)[:, None]
        count = np.bincount(offsets.ravel(), minlength=resamples * n).reshape(resamples, n)
        count = count.astype(np.float64)  # exact; the products below are BLAS's
        count.flags.writeable = False
        counts.append(count)
    return tuple(counts)


def resample_counts(
    n_seeds: Sequence[int], *, paired: bool, resamples: int, seed: int
) -> list[np.ndarray]:
    """How often each seed is drawn in each resample: one [resamples, n] array per sample
    (whole numbers, as float64), its rows summing to n. The seeds are drawn with replacement by
    `np.random.default_rng(seed)`: one set for all samples when paired (their seeds
    correspond), otherwise one per sample, in order. Every statistic with a counts form is a
    function of these and the data, so that no resample is gathered: the mean is one matrix
    product, `counts @ x / n`."""
    return list(_draw(tuple(n_seeds), paired, resamples, seed))


def _indices(counts: np.ndarray) -> np.ndarray:
    """The seeds of each resample [resamples, n] from its counts (in seed order: the
    statistics are symmetric in the seeds)."""
    resamples, n = counts.shape
    repeats = counts.ravel().astype(np.int64)
    return np.repeat(np.tile(np.arange(n), resamples), repeats).reshape(resamples, n)


def _percentiles(boot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The percentile interval of the resampled statistic [resamples, ...]: its PERCENTS
    quantiles with linear interpolation between order statistics, to the bit as
    `np.percentile(boot, PERCENTS, axis=0)` (and so `scipy.stats.bootstrap`'s percentile
    method) computes them, from one partial sort of the four order statistics they need."""
    boot = np.asarray(boot, dtype=np.float64)
    n = boot.shape[0]
    position = (n - 1) * (np.asarray(PERCENTS) / 100)  # numpy's virtual index, 'linear'
    below = np.floor(position)
    gamma = position - below
    below = below.astype(np.intp)
    above = np.minimum(below + 1, n - 1)
    ordered = np.partition(boot, np.unique(np.concatenate([below, above])), axis=0)
    bounds = []
    for k in range(2):
        a, b, t = ordered[below[k]], ordered[above[k]], gamma[k]
        diff = b - a
        bounds.append(b - diff * (1 - t) if t >= 0.5 else a + diff * t)  # numpy's _lerp
    return bounds[0], bounds[1]


def resampled_mean(counts: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Each resample's mean [resamples, columns] of x [n, columns]: one matrix product."""
    return (counts @ x) / x.shape[0]


def resampled_iqm(counts: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Each resample's interquartile mean [resamples, columns] (`iqm`, scipy's trim_mean:
    the mean of the sorted values at positions int(n/4) .. n - int(n/4) - 1): per column,
    the seeds in sorted order, each resample's copies of a value weighted by how many of
    them fall inside that window of its sorted resample; one matrix product per column."""
    n = x.shape[0]
    cut = int(0.25 * n)
    lo, hi = cut, n - cut
    out = np.empty((counts.shape[0], x.shape[1]))
    for j in range(x.shape[1]):
        order = np.argsort(x[:, j], kind="stable")
        drawn = counts[:, order]
        upper = np.cumsum(drawn, axis=1)
        inside = np.clip(np.minimum(upper, hi) - np.maximum(upper - drawn, lo), 0, None)
        out[:, j] = (inside @ x[order, j]) / (hi - lo)
    return out


def resampled_p_lower(
    counts_x: np.ndarray, counts_y: np.ndarray, x: np.ndarray, y: np.ndarray
) -> np.ndarray:
    """Each resample's P(X < Y) + P(X = Y)/2 [resamples, columns] (`_p_lower`): the pairs
    (i, j) of a resample count counts_x[i] * counts_y[j] times, so per column it is the
    bilinear form counts_x K counts_y / (n m), K[i, j] = [x_i < y_j] + [x_i = y_j] / 2."""
    n, m = x.shape[0], y.shape[0]
    out = np.empty((counts_x.shape[0], x.shape[1]))
    for j in range(x.shape[1]):
        below = x[:, j, None] < y[None, :, j]
        kernel = below + 0.5 * (x[:, j, None] == y[None, :, j])
        out[:, j] = np.einsum("rn,rn->r", counts_x @ kernel, counts_y) / (n * m)
    return out


Resampled = Callable[[list[np.ndarray], list[np.ndarray]], np.ndarray]


def _counted_boot(
    samples: Sequence[np.ndarray], resampled: Resampled, counts: Sequence[np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """The interval of a statistic given as `resampled(counts, samples)` [resamples,
    columns] (`resampled_mean`, ...), in blocks of columns that hold at most BATCH_ELEMENTS
    resampled values."""
    trailing = samples[0].shape[1:]
    flat = [s.reshape(s.shape[0], -1) for s in samples]
    resamples, columns = counts[0].shape[0], flat[0].shape[1]
    block = max(1, BATCH_ELEMENTS // resamples)
    lo, hi = np.empty(columns), np.empty(columns)
    for start in range(0, columns, block):
        cols = slice(start, start + block)
        lo[cols], hi[cols] = _percentiles(resampled(list(counts), [x[:, cols] for x in flat]))
    return lo.reshape(trailing), hi.reshape(trailing)


def _gathered_boot(
    samples: Sequence[np.ndarray],
    statistic: Callable[..., np.ndarray],
    counts: Sequence[np.ndarray],
) -> tuple[np.ndarray, np.ndarray]:
    """The interval of any other vectorized statistic (the median, a caller's own): the
    resampled samples gathered in batches of resamples that hold at most BATCH_ELEMENTS
    values, the statistic over their seeds."""
    index = [_indices(c) for c in counts]
    resamples = index[0].shape[0]
    size = max(int(np.prod(sample.shape)) for sample in samples)
    batch = max(1, BATCH_ELEMENTS // size)
    parts = []
    for start in range(0, resamples, batch):
        drawn = [
            np.moveaxis(s[i[start : start + batch]], 1, -1)
            for s, i in zip(samples, index, strict=True)
        ]
        parts.append(np.asarray(statistic(*drawn, axis=-1)))
    return _percentiles(np.concatenate(parts, axis=0))


def bootstrap(
    samples: Sequence[np.ndarray],
    statistic: Callable[..., np.ndarray],
    *,
    paired: bool = False,
    resamples: int = RESAMPLES,
    seed: int = 0,
) -> Interval:
    """`statistic(*samples)` and its 95% percentile-bootstrap interval over seeds.

    Vectorized: the resamples' seeds are drawn at once and counted (`resample_counts`); the
    mean, the IQM and P(lower) of every resample are computed from the counts by matrix
    products (`resampled_mean`, `resampled_iqm`, `resampled_p_lower`), without gathering a
    resample; any other statistic is computed on the gathered resamples in batches. From
    the same seed it draws the resamples `scipy.stats.bootstrap` draws (all at once), and
    gives its percentile interval to rounding (tests/analysis/test_stats.py); the interval is
    a deterministic function of the data, `resamples` and `seed`.

    Args:
      samples: arrays with the seeds on axis 0 and any trailing axes (steps, thresholds);
        the statistic is computed along the seeds, independently for every trailing index.
      statistic: `f(*samples, axis=-1)`, vectorized (e.g. `mean`, `iqm`).
      paired: resample one set of seed indices for every sample (their seeds correspond:
        seed i shares its true model); otherwise each sample is resampled on its own.
      resamples: bootstrap resamples; seed: the resampling's seed.

    Raises:
      ValueError: a sample is empty or holds a non-finite value; paired samples differ in
        their number of seeds.
    """
    resampled = RESAMPLED.get(statistic)
    return _bootstrap(samples, statistic, resampled, paired=paired, resamples=resamples, seed=seed)


def _bootstrap(
    samples: Sequence[np.ndarray],
    statistic: Callable[..., np.ndarray],
    resampled: Resampled | None,
    *,
    paired: bool,
    resamples: int,
    seed: int,
) -> Interval:
    """`bootstrap`, with the statistic's counts form `resampled` (None: gather)."""
    samples = [_finite(f"sample {i}", sample) for i, sample in enumerate(samples)]
    if resamples < 1:
        raise ValueError(f"resamples={resamples} is not allowed: expected an integer >= 1")
    if paired and len({sample.shape[0] for sample in samples}) > 1:
        shapes = [sample.shape[0] for sample in samples]
        raise ValueError(f"paired samples must have the same seeds, got {shapes} seeds")
    point = np.asarray(statistic(*(np.moveaxis(s, 0, -1) for s in samples), axis=-1))
    if all(sample.shape[0] < 2 for sample in samples):
        nan = np.full_like(point, np.nan, dtype=np.float64)
        return Interval(point, nan, nan.copy())
    n_seeds = [sample.shape[0] for sample in samples]
    counts = _draw(tuple(n_seeds), paired, resamples, seed)
    if resampled is None:
        lo, hi = _gathered_boot(samples, statistic, counts)
    else:
        lo, hi = _counted_boot(samples, resampled, counts)
    return Interval(point, np.asarray(lo), np.asarray(hi))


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
    one = ONE_SAMPLE[stat]

    def diff(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
        return stat(a, axis=axis) - stat(b, axis=axis)

    def resampled(counts: list[np.ndarray], samples: list[np.ndarray]) -> np.ndarray:
        return one(counts[0], samples[0]) - one(counts[1], samples[1])

    return _bootstrap([x, y], diff, resampled, paired=paired, resamples=resamples, seed=seed)


def _p_lower(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
    """P(X < Y) + P(X = Y)/2 over all pairs of entries along `axis` (the Mann-Whitney U
    statistic over n m): for each x, the y above it and half the y equal to it, counted in
    the sorted y (n log m a column, never an n x m array)."""
    x, y = np.moveaxis(np.asarray(x), axis, -1), np.moveaxis(np.asarray(y), axis, -1)
    n, m = x.shape[-1], y.shape[-1]
    lead = np.broadcast_shapes(x.shape[:-1], y.shape[:-1])
    xs = np.broadcast_to(x, (*lead, n)).reshape(-1, n)
    ys = np.sort(np.broadcast_to(y, (*lead, m)).reshape(-1, m), axis=-1)
    pairs = np.empty(len(xs))
    for k, (row_x, row_y) in enumerate(zip(xs, ys, strict=True)):
        left = np.searchsorted(row_y, row_x, side="left")
        right = np.searchsorted(row_y, row_x, side="right")
        pairs[k] = (m - right).sum() + 0.5 * (right - left).sum()
    return (pairs / (n * m)).reshape(lead)


def probability_of_improvement(
    x: np.ndarray, y: np.ndarray, *, paired: bool, resamples: int = RESAMPLES, seed: int = 0
) -> Interval:
    """rliable's probability of improvement of x over y, P(X < Y) (lower is better): the
    chance that a seed of x ends below a seed of y, ties counting half, with its interval."""
    return bootstrap([x, y], _p_lower, paired=paired, resamples=resamples, seed=seed)


def _one(resampled: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> Resampled:
    def of_one_sample(counts: list[np.ndarray], samples: list[np.ndarray]) -> np.ndarray:
        return resampled(counts[0], samples[0])

    return of_one_sample


def _of_two(counts: list[np.ndarray], samples: list[np.ndarray]) -> np.ndarray:
    return resampled_p_lower(counts[0], counts[1], samples[0], samples[1])


# The statistics with a counts form (`resample_counts`): their resamples are never gathered.
ONE_SAMPLE: dict[Callable[..., np.ndarray], Callable[[np.ndarray, np.ndarray], np.ndarray]] = {
    mean: resampled_mean,
    iqm: resampled_iqm,
}
RESAMPLED: dict[Callable[..., np.ndarray], Resampled] = {
    **{stat: _one(form) for stat, form in ONE_SAMPLE.items()},
    _p_lower: _of_two,
}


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
    shares = []
    for height in range(n_blocks):
        share = (states == height).astype(np.float64)
        if window > 1:
            share = pd.DataFrame(share.T).rolling(window, center=True, min_periods=1).mean()
            share = share.to_numpy().T
        shares.append(share if keep is None else share[:, keep])
    # every height's band from the same resamples, in one bootstrap: [seeds, height, step]
    band = bootstrap([np.stack(shares, axis=1)], mean, resamples=resamples, seed=seed)
    return {h: Interval(band.point[h], band.lo[h], band.hi[h]) for h in range(n_blocks)}
