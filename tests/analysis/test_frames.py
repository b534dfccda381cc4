"""Reading a parquet file while another thread keeps replacing it atomically, and one written
in parts (read back in row-key order); the learning curves' interval, undefined (NaN) for
one seed."""

import threading
import types
import warnings

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from jaxcur.analysis import plots
from jaxcur.analysis.frames import ParquetParts, curves_frame, method_column, read_table
from jaxcur.core.constants import CURVE_METRICS
from jaxcur.io.files import read_parquet, write_atomic


def test_read_parquet_sees_whole_versions_while_a_writer_replaces_the_file(tmp_path):
    path = tmp_path / "log.parquet"
    stop = threading.Event()

    def frame(n):
        return pd.DataFrame({"a": np.arange(n), "s": [str(i) * (i % 7) for i in range(n)]})

    def writer():
        n = 1
        while not stop.is_set():
            write_atomic(path, lambda tmp, n=n: frame(n).to_parquet(tmp, index=False))
            n += 1

    write_atomic(path, lambda tmp: frame(1).to_parquet(tmp, index=False))
    thread = threading.Thread(target=writer, daemon=True)
    thread.start()
    try:
        for _ in range(300):  # a plain pd.read_parquet(path) fails here within a few hundred
            got = read_parquet(path)
            pd.testing.assert_frame_equal(got, frame(len(got)))
    finally:
        stop.set()
        thread.join()


def test_read_parquet_selects_columns(tmp_path):
    path = tmp_path / "t.parquet"
    pd.DataFrame({"a": [1, 2], "b": [3, 4]}).to_parquet(path, index=False)
    assert list(read_parquet(path, columns=["b"]).columns) == ["b"]


def batch(seeds: int, steps: int = 5) -> types.SimpleNamespace:
    """A stand-in for experiment.BatchResult: what curves_frame reads, seeds x steps."""
    rng = np.random.default_rng(seeds)
    records = types.SimpleNamespace(
        state=np.zeros((seeds, steps), np.int32),
        distance=rng.uniform(0, 1, (seeds, steps)),
        margin_error=rng.uniform(0, 1, (seeds, steps)),
    )
    initial = rng.uniform(0, 1, (seeds, 2))
    return types.SimpleNamespace(initial=initial, records=records, start=0, first_step=0)


def test_one_seed_has_no_interval_and_says_so():
    with pytest.warns(UserWarning, match="one seed gives no 95% interval"):
        frame = curves_frame("curiosity", batch(1))
    assert len(frame) == 6 and (frame["n_seeds"] == 1).all()
    for name in CURVE_METRICS:
        assert np.isfinite(frame[f"{name}_mean"]).all()
        assert frame[f"{name}_lo"].isna().all() and frame[f"{name}_hi"].isna().all()


def test_two_seeds_have_a_finite_interval_around_the_mean():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        frame = curves_frame("curiosity", batch(2))
    for name in CURVE_METRICS:
        lo, mean, hi = (frame[f"{name}_{end}"] for end in ("lo", "mean", "hi"))
        assert np.isfinite(lo).all() and np.isfinite(hi).all()
        assert (lo <= mean).all() and (mean <= hi).all() and (lo < hi).any()


def test_fig5_draws_a_one_seed_curve_without_a_band():
    with pytest.warns(UserWarning):
        curves = curves_frame("curiosity", batch(1))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        figure = plots.fig5(curves)
    linear, log = figure.axes[:2], figure.axes[2:]  # the log-step row starts at step 1
    for axes, first in ((linear, 0), (log, 1)):
        for ax, (metric, _, _) in zip(axes, plots.PANELS, strict=True):
            (line,) = ax.get_lines()  # the mean is drawn
            means = curves[curves["step"] >= first][f"{metric}_mean"]
            np.testing.assert_allclose(line.get_ydata(), means)
            assert all(len(band.get_paths()) == 0 for band in ax.collections)  # no band filled


def test_method_column_is_a_categorical_over_the_jobs_methods():
    from jaxcur.analysis.frames import method_column

    methods = ["random", "optimistic", "curiosity"]
    parts = [pd.Series(method_column(m, 3, methods)) for m in methods]
    column = pd.concat(parts, ignore_index=True)
    assert isinstance(column.dtype, pd.CategoricalDtype)
    assert list(column.cat.categories) == methods
    assert column.tolist() == ["random"] * 3 + ["optimistic"] * 3 + ["curiosity"] * 3
    alone = method_column("kl", 2)
    assert list(alone.categories) == ["kl"] and alone.tolist() == ["kl", "kl"]
    with pytest.raises(ValueError, match="'kl' is not one of the job's methods"):
        method_column("kl", 2, methods)


def test_a_table_written_in_parts_reads_back_in_row_key_order(tmp_path):
    """Two chunks of steps of two seeds: parts of one file, read back by method, seed, step."""
    methods = ["random", "curiosity"]

    def part(method: str, steps: list[int]) -> pd.DataFrame:
        seeds, step = np.repeat([0, 1], len(steps)), np.tile(steps, 2)
        return pd.DataFrame(
            {
                "method": method_column(method, len(step), methods),
                "seed": seeds.astype(np.int32),
                "step": np.asarray(step, np.int32),
                "distance": (10 * seeds + step).astype(np.float32),
            }
        )

    path = tmp_path / "metrics.parquet"
    parts = [part(m, steps) for m in methods for steps in ([1, 2], [3])]
    with ParquetParts(path) as table:
        for frame in parts:
            table.append(frame)
    assert pq.ParquetFile(path).num_row_groups == 4
    whole = pd.concat(parts, ignore_index=True)
    order = whole.sort_values(["method", "seed", "step"]).index
    pd.testing.assert_frame_equal(
        read_table(path), whole.loc[order].reset_index(drop=True), check_exact=True
    )
    pd.testing.assert_frame_equal(
        read_table(path, ["seed"]), whole[["seed"]].loc[order].reset_index(drop=True)
    )
