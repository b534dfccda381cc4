"""The vectorized sweep: each grid point gives the numbers of a separate run of that point."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from jaxcur.analysis import sweep_tables
from jaxcur.config import ExperimentConfig, grid_points
from jaxcur.core.checks import ConfigError
from jaxcur.core.params import WorldConfig
from jaxcur.engine import sweep
from jaxcur.engine.experiment import run_batch

CONFIG = ExperimentConfig(
    world=WorldConfig(n_blocks=5),
    methods=("curiosity",),
    seeds=3,
    steps=40,
    chunk=20,
    trace_seeds=(),
)
GRID = {"alpha": [0.5, 2.0], "gamma": [0.5, 0.9], "transition_lr": [None, 0.2]}


def test_grid_points_equal_separate_runs() -> None:
    points = grid_points(CONFIG, GRID)
    assert len(points) == 8
    result = sweep.run_grid(CONFIG, "curiosity", points, progress=False)
    table = sweep_tables.grid_frame(CONFIG, "curiosity", points, result)
    assert len(table) == 8 * CONFIG.seeds
    for point in points[::3]:  # a few points, each as its own run
        agent = dataclasses.replace(CONFIG.agent, **point)
        alone = run_batch(dataclasses.replace(CONFIG, agent=agent), "curiosity", progress=False)
        rows = table
        for key, value in point.items():
            rows = rows[rows[key].isna()] if value is None else rows[rows[key] == value]
        rows = rows.sort_values("seed")
        np.testing.assert_array_equal(rows["seed"], np.arange(CONFIG.seeds))
        np.testing.assert_array_equal(rows["final_distance"], alone.records.distance[:, -1])
        np.testing.assert_array_equal(rows["final_margin_error"], alone.records.margin_error[:, -1])
        area = np.trapezoid(alone.records.distance.astype(np.float64), axis=1)
        np.testing.assert_allclose(rows["distance_auc"], area, rtol=1e-12)


def test_a_streamed_sweep_gives_the_tables_of_one_held_in_memory() -> None:
    """stream_grid hands GridTables one chunk at a time (2 here) and keeps no records: the
    same rows (areas summed a chunk at a time, to rounding) and the same curves."""
    points = grid_points(CONFIG, {"alpha": [0.5, 2.0], "gamma": [0.9]})
    held = sweep.run_grid(CONFIG, "curiosity", points, progress=False)
    pieces = []

    class Counting(sweep_tables.GridTables):
        def __call__(self, piece):
            pieces.append(piece.records.distance.shape)
            super().__call__(piece)

    streamed = Counting(CONFIG, "curiosity", points)
    sweep.stream_grid(CONFIG, "curiosity", points, streamed, progress=False)
    assert pieces == [(len(points) * CONFIG.seeds, CONFIG.chunk)] * 2
    expected = sweep_tables.grid_frame(CONFIG, "curiosity", points, held)
    got = streamed.frame()
    auc = ["distance_auc", "margin_error_auc"]
    pd.testing.assert_frame_equal(got.drop(columns=auc), expected.drop(columns=auc))
    np.testing.assert_allclose(got[auc], expected[auc], rtol=1e-12)
    curves = sweep_tables.grid_curves(CONFIG, "curiosity", points, held)
    pd.testing.assert_frame_equal(streamed.curves(), curves)


@pytest.mark.parametrize(
    ("grid", "named"),
    [
        ({"beta": [1.0]}, "unknown grid key 'beta'"),
        ({"alpha": [1.0, -1.0]}, "grid.alpha=[1.0, -1.0] is not allowed: its value -1.0"),
        ({"gamma": [1.0]}, "grid.gamma=[1.0] is not allowed: its value 1.0"),
        ({"alpha": []}, "grid.alpha=[]"),
    ],
)
def test_bad_grid_is_rejected_by_name(grid: dict, named: str) -> None:
    with pytest.raises(ConfigError) as error:
        grid_points(CONFIG, grid)
    assert named in str(error.value)


def test_a_point_of_a_signal_sweep_equals_its_separate_run() -> None:
    """Any registered signal sweeps: kl keeps a state of its own, batched per grid point."""
    config = dataclasses.replace(CONFIG, methods=("kl",), steps=30)
    points = grid_points(config, {"alpha": [0.5, 2.0], "transition_lr": [None, 0.2]})
    table = sweep_tables.grid_frame(
        config, "kl", points, sweep.run_grid(config, "kl", points, progress=False)
    )
    point = points[-1]
    alone = run_batch(
        dataclasses.replace(config, agent=dataclasses.replace(config.agent, **point)),
        "kl",
        progress=False,
    )
    rows = table[
        (table["alpha"] == point["alpha"]) & (table["transition_lr"] == point["transition_lr"])
    ]
    np.testing.assert_array_equal(
        rows.sort_values("seed")["final_distance"], alone.records.distance[:, -1]
    )
    assert set(table["method"]) == {"kl"}
