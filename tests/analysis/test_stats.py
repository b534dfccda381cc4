"""jaxcur.analysis.stats against direct NumPy computations on fixed data."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from jaxcur.analysis import stats

RNG = np.random.default_rng(12345)
DATA = RNG.gamma(2.0, 1.5, size=(60, 3))  # 60 seeds, 3 points: skewed, as distances are


def plain_bootstrap(samples, statistic, resamples=20000, paired=False, seed=99):
    """A percentile bootstrap written out: draw seeds with replacement, take the 2.5% and
    97.5% quantiles of the statistic (an independent generator, more resamples)."""
    rng = np.random.default_rng(seed)
    values = []
    for _ in range(resamples):
        if paired:
            index = rng.integers(0, len(samples[0]), len(samples[0]))
            drawn = [s[index] for s in samples]
        else:
            drawn = [s[rng.integers(0, len(s), len(s))] for s in samples]
        values.append(statistic(*drawn))
    return np.quantile(np.asarray(values), [0.025, 0.975], axis=0)


def test_normal_interval_is_mean_plus_minus_z_sem() -> None:
    band = stats.normal_interval(DATA)
    half = stats.Z_95 * DATA.std(axis=0, ddof=1) / np.sqrt(len(DATA))
    np.testing.assert_allclose(band.point, DATA.mean(axis=0))
    np.testing.assert_allclose(band.hi - band.point, half)
    np.testing.assert_allclose(band.point - band.lo, half)
    one = stats.normal_interval(DATA[:1])
    assert np.isnan(one.lo).all() and np.isnan(one.hi).all()


def test_iqm_is_the_mean_of_the_middle_half() -> None:
    values = np.arange(1.0, 9.0)[::-1]  # 8 values: the middle half is 3, 4, 5, 6
    assert stats.iqm(values) == pytest.approx(4.5)
    column = np.sort(DATA[:, 0])
    assert stats.iqm(DATA[:, 0]) == pytest.approx(column[15:45].mean())
    np.testing.assert_allclose(stats.iqm(DATA.T), [np.sort(c)[15:45].mean() for c in DATA.T])


@pytest.mark.parametrize("name", ["mean", "iqm"])
def test_bootstrap_matches_a_plain_percentile_bootstrap(name: str) -> None:
    function = stats.STATISTICS[name]
    interval = stats.bootstrap([DATA], function, resamples=20000, seed=1)
    expected = plain_bootstrap([DATA], lambda x: function(x, axis=0))
    np.testing.assert_allclose(interval.point, function(DATA, axis=0))
    sem = DATA.std(axis=0) / np.sqrt(len(DATA))
    # two Monte Carlo estimates of the same quantiles agree to a few % of the spread
    np.testing.assert_allclose(interval.lo, expected[0], atol=0.06 * sem.max() * 4)
    np.testing.assert_allclose(interval.hi, expected[1], atol=0.06 * sem.max() * 4)
    assert (interval.lo < interval.point).all() and (interval.point < interval.hi).all()


def test_bootstrap_is_a_function_of_data_and_seed() -> None:
    first = stats.bootstrap([DATA], stats.mean, seed=3)
    again = stats.bootstrap([DATA], stats.mean, seed=3)
    other = stats.bootstrap([DATA], stats.mean, seed=4)
    np.testing.assert_array_equal(first.lo, again.lo)
    np.testing.assert_array_equal(first.hi, again.hi)
    assert not np.array_equal(first.lo, other.lo)


def test_bootstrap_refuses_what_cannot_be_right() -> None:
    bad = DATA.copy()
    bad[7, 1] = np.nan
    with pytest.raises(ValueError, match=r"non-finite value nan at index \[7, 1\]"):
        stats.bootstrap([bad], stats.mean)
    with pytest.raises(ValueError, match="no seeds"):
        stats.bootstrap([np.zeros((0, 3))], stats.mean)
    with pytest.raises(ValueError, match="same seeds"):
        stats.difference(DATA, DATA[:10], paired=True)
    with pytest.raises(ValueError, match="resamples=0"):
        stats.bootstrap([DATA], stats.mean, resamples=0)


def correlated(n: int = 80, shift: float = -0.3) -> tuple[np.ndarray, np.ndarray]:
    """Two methods on shared seeds: a large seed effect both see, small method noise."""
    rng = np.random.default_rng(7)
    seed_effect = rng.normal(10.0, 3.0, (n, 1))
    x = seed_effect + shift + rng.normal(0, 0.2, (n, 2))
    y = seed_effect + rng.normal(0, 0.2, (n, 2))
    return x, y


def test_paired_difference_is_the_mean_per_seed_difference_and_narrower() -> None:
    x, y = correlated()
    paired = stats.difference(x, y, paired=True, seed=0)
    unpaired = stats.difference(x, y, paired=False, seed=0)
    np.testing.assert_allclose(paired.point, (x - y).mean(axis=0))
    np.testing.assert_allclose(unpaired.point, paired.point)
    expected = plain_bootstrap([x - y], lambda d: d.mean(axis=0), resamples=5000)
    np.testing.assert_allclose(paired.lo, expected[0], atol=0.01)
    np.testing.assert_allclose(paired.hi, expected[1], atol=0.01)
    # the seed effect cancels in the paired difference only
    assert ((paired.hi - paired.lo) < (unpaired.hi - unpaired.lo) / 5).all()
    assert (paired.hi < 0).all()  # x is ahead, significantly, paired
    assert (unpaired.lo < 0).all() and (unpaired.hi > 0).all()  # not resolved unpaired
    # independent seeds: pairing buys nothing, the widths agree
    rng = np.random.default_rng(3)
    a, b = rng.normal(0, 1, (200, 1)), rng.normal(0, 1, (200, 1))
    width_paired = np.ptp(stats.difference(a, b, paired=True)[1:])
    width_unpaired = np.ptp(stats.difference(a, b, paired=False)[1:])
    assert width_paired == pytest.approx(width_unpaired, rel=0.15)


def test_probability_of_improvement_counts_pairs_ties_half() -> None:
    x = np.array([1.0, 2.0, 2.0, 5.0])
    y = np.array([2.0, 3.0, 0.5])
    lower = sum((xi < yj) + 0.5 * (xi == yj) for xi in x for yj in y) / (len(x) * len(y))
    result = stats.probability_of_improvement(x[:, None], y[:, None], paired=False)
    assert result.point[0] == pytest.approx(lower)
    reverse = stats.probability_of_improvement(y[:, None], x[:, None], paired=False)
    assert result.point[0] + reverse.point[0] == pytest.approx(1.0)
    a, b = correlated()
    paired = stats.probability_of_improvement(a, b, paired=True)
    direct = [
        np.mean((a[:, k, None] < b[None, :, k]) + 0.5 * (a[:, k, None] == b[None, :, k]))
        for k in range(2)
    ]
    np.testing.assert_allclose(paired.point, direct)
    assert (paired.lo <= paired.point).all() and (paired.point <= paired.hi).all()


def test_profile_is_the_share_of_seeds_at_most_tau() -> None:
    values = DATA[:, 0]
    taus = np.linspace(0, values.max(), 25)
    band = stats.profile(values, taus)
    np.testing.assert_allclose(band.point, [(values <= t).mean() for t in taus])
    assert (np.diff(band.point) >= 0).all() and band.point[-1] == 1.0
    assert (band.lo <= band.point + 1e-12).all() and (band.hi >= band.point - 1e-12).all()


def test_steps_to_reach_is_the_first_step_at_or_below_and_censors_the_rest() -> None:
    curves = np.array([[9.0, 7.0, 6.0, 8.0], [9.0, 9.0, 9.0, 9.0], [5.0, 9.0, 9.0, 9.0]])
    steps = np.array([1, 2, 3, 4])
    assert stats.steps_to_reach(curves, steps, 7.0).tolist() == [2, 5, 1]


def test_auc_is_the_trapezoid_area() -> None:
    steps = np.array([1, 2, 4])
    values = np.array([[2.0, 4.0, 0.0]])
    assert stats.auc(values, steps)[0] == pytest.approx((2 + 4) / 2 + 2 * (4 + 0) / 2)


def test_stage_bands_and_stage_shares_agree() -> None:
    rng = np.random.default_rng(0)
    states = rng.integers(0, 3, (30, 12))
    metrics = pd.DataFrame(
        {
            "method": "m",
            "seed": np.repeat(np.arange(30), 12),
            "step": np.tile(np.arange(1, 13), 30),
            "state": states.reshape(-1),
        }
    )
    for window in (1, 3):
        shares = stats.stage_shares(metrics, 3, window=window)
        bands = stats.stage_bands(states, 3, window=window, resamples=500)
        for height in range(3):
            np.testing.assert_allclose(bands[height].point, shares[f"h{height}"].to_numpy())
            assert (bands[height].lo <= bands[height].point + 1e-12).all()
    keep = np.zeros(12, bool)
    keep[[0, 5]] = True
    picked = stats.stage_bands(states, 3, keep=keep, resamples=200)
    assert picked[0].point.shape == (2,)


def test_the_statistics_need_no_scipy() -> None:
    """scipy takes seconds to import and is a test dependency only: every statistic of a
    comparison is NumPy's (a process of its own shows what it loads)."""
    import subprocess
    import sys

    code = (
        "import sys, numpy as np; from jaxcur.analysis import stats;"
        "x = np.arange(10.0)[:, None]; stats.bootstrap([x], stats.iqm, resamples=50);"
        "stats.difference(x, x[::-1], 'iqm', paired=True, resamples=50);"
        "stats.probability_of_improvement(x, x + 1, paired=False, resamples=50);"
        "stats.bootstrap([x], np.median, resamples=50);"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('scipy', 'jax')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


SCIPY_CASES = {
    "mean": ([DATA], stats.mean, False),
    "iqm": ([DATA], stats.iqm, False),
    "median": ([DATA], np.median, False),
    "difference-paired": (list(correlated()), "mean", True),
    "difference-unpaired": (list(correlated()), "mean", False),
    "improvement-paired": (list(correlated()), "P", True),
}


@pytest.mark.parametrize("case", list(SCIPY_CASES))
def test_the_vectorized_bootstrap_is_scipys_percentile_bootstrap(case: str) -> None:
    """Ours draws the resamples scipy.stats.bootstrap draws from the same seed (all at
    once) and takes the same percentiles: the same interval, to rounding. From another
    seed, the bounds agree to Monte Carlo error, a small share of the interval."""
    from scipy.stats import bootstrap as scipy_bootstrap

    samples, what, paired = SCIPY_CASES[case]
    if what == "mean" and len(samples) == 2:

        def ours(seed):
            return stats.difference(*samples, paired=paired, resamples=20000, seed=seed)

        def function(x, y, axis=-1):
            return np.mean(x, axis=axis) - np.mean(y, axis=axis)
    elif what == "P":

        def ours(seed):
            return stats.probability_of_improvement(
                *samples, paired=paired, resamples=20000, seed=seed
            )

        function = stats._p_lower
    else:

        def ours(seed):
            return stats.bootstrap(samples, what, resamples=20000, seed=seed)

        function = what

    def theirs(seed):
        return scipy_bootstrap(
            samples,
            function,
            n_resamples=20000,
            paired=paired,
            vectorized=True,
            axis=0,
            method="percentile",
            random_state=np.random.default_rng(seed),
        ).confidence_interval

    same, other = ours(5), theirs(5)
    np.testing.assert_allclose(same.lo, other.low, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(same.hi, other.high, rtol=1e-9, atol=1e-12)
    assert (same.lo <= same.point).all() and (same.point <= same.hi).all()
    another = theirs(6)
    spread = np.asarray(another.high) - np.asarray(another.low)
    np.testing.assert_allclose(same.lo, another.low, atol=0.05 * spread.max())
    np.testing.assert_allclose(same.hi, another.high, atol=0.05 * spread.max())


def plain_mean(x, axis=-1):
    return np.mean(x, axis=axis)


def plain_iqm(x, axis=-1):
    return stats.iqm(x, axis=axis)


def plain_p_lower(x, y, axis=-1):
    return stats._p_lower(x, y, axis=axis)


@pytest.mark.parametrize("paired", [True, False], ids=["paired", "unpaired"])
def test_the_counts_forms_equal_the_gathered_resamples(paired: bool) -> None:
    """The counts forms (mean, IQM, P(lower), differences) and the gathered path (any
    statistic: the same function under another name) see the same resamples and give the
    same interval; ties, odd seed counts and a window cut inside a run of equal values
    included."""
    x, y = correlated(n=41)
    x[:6] = x[6]  # ties, across the IQM window's edge once sorted
    y[:4] = x[6]  # and between the samples (P(lower) counts them half)
    kw = {"paired": paired, "resamples": 3000, "seed": 2}
    cases = [
        (stats.bootstrap([x], stats.mean, **kw), stats.bootstrap([x], plain_mean, **kw)),
        (stats.bootstrap([x], stats.iqm, **kw), stats.bootstrap([x], plain_iqm, **kw)),
        (
            stats.probability_of_improvement(x, y, **kw),
            stats.bootstrap([x, y], plain_p_lower, **kw),
        ),
    ]
    for name, plain in (("mean", plain_mean), ("iqm", plain_iqm)):

        def plain_difference(a, b, axis=-1, plain=plain):
            return plain(a, axis=axis) - plain(b, axis=axis)

        fast = stats.difference(x, y, name, **kw)
        cases.append((fast, stats.bootstrap([x, y], plain_difference, **kw)))
    for fast, slow in cases:
        np.testing.assert_allclose(fast, slow, rtol=1e-10, atol=1e-12)


def test_resample_counts_count_the_seeds_numpy_draws() -> None:
    counts = stats.resample_counts([5, 3], paired=False, resamples=4, seed=0)
    rng = np.random.default_rng(0)
    for count, n in zip(counts, [5, 3], strict=True):
        drawn = rng.integers(0, n, (4, n))
        assert count.shape == (4, n)
        np.testing.assert_array_equal(count, [np.bincount(row, minlength=n) for row in drawn])
        np.testing.assert_array_equal(stats._indices(count), np.sort(drawn, axis=1))
    paired = stats.resample_counts([5, 5], paired=True, resamples=4, seed=0)
    np.testing.assert_array_equal(paired[0], paired[1])
    with pytest.raises(ValueError, match="read-only"):
        paired[0][0, 0] = 7  # the cached draws cannot be changed by a caller


def test_iqm_and_p_lower_are_scipys() -> None:
    """`iqm` computes scipy's trim_mean as it does; `_p_lower` counted pair by pair is the
    Mann-Whitney U statistic over n m (scipy's, ties counting half)."""
    from scipy import stats as scipy_stats

    values = np.round(DATA, 1)  # ties
    np.testing.assert_array_equal(stats.iqm(values.T), scipy_stats.trim_mean(values, 0.25))
    x, y = values[:25, 0], values[25:, 0]
    u = scipy_stats.mannwhitneyu(y, x, alternative="two-sided").statistic
    assert stats._p_lower(x, y) == pytest.approx(u / (25 * 35), rel=1e-12)


def test_a_large_bootstrap_holds_a_bounded_block_at_once(monkeypatch) -> None:
    """Blocks of columns (the weights path) and of resamples (the gathered path) give the
    interval of one pass."""
    whole = stats.bootstrap([DATA], stats.mean, resamples=500, seed=1)
    whole_iqm = stats.bootstrap([DATA], stats.iqm, resamples=500, seed=1)
    monkeypatch.setattr(stats, "BATCH_ELEMENTS", 700)
    np.testing.assert_allclose(stats.bootstrap([DATA], stats.mean, resamples=500, seed=1), whole)
    np.testing.assert_allclose(stats.bootstrap([DATA], stats.iqm, resamples=500, seed=1), whole_iqm)


@pytest.mark.parametrize("resamples", [1, 2, 7, 2000])
def test_the_percentile_bounds_are_numpys_to_the_bit(resamples: int) -> None:
    boot = np.random.default_rng(resamples).gamma(2.0, 1.0, (resamples, 5, 3))
    lo, hi = stats._percentiles(boot)
    expected = np.percentile(boot, stats.PERCENTS, axis=0)
    np.testing.assert_array_equal(lo, expected[0])
    np.testing.assert_array_equal(hi, expected[1])
