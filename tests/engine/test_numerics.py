"""Numerics are checked, not hoped for: the predictors' counts, the runtime checks, the
precision at a tiny alpha and the config's alpha and n_blocks bounds."""

from __future__ import annotations

import importlib.util
from fractions import Fraction
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcur.config import ExperimentConfig, from_mapping
from jaxcur.core import params, rls, world
from jaxcur.core.checks import ConfigError
from jaxcur.core.constants import MAX_BLOCKS
from jaxcur.core.params import AgentConfig, WorldConfig, agent_params, check_alpha
from jaxcur.engine import numerics
from jaxcur.engine.experiment import make_run, run_batch, seed_keys
from jaxcur.engine.numerics import NumericsError
from jaxcur.reference import exact


@pytest.mark.parametrize("method", ["random", "optimistic", "curiosity"])
def test_predictor_counts_are_the_transition_counts_of_every_method(method: str) -> None:
    """Every step counts (s, a) once in the predictors and once in the transition model, and
    its label into b: the two counts agree, the label sums are bounded by them, and each
    action's sum is in its height's bias entry."""
    config = ExperimentConfig(
        world=WorldConfig(n_blocks=4), methods=(method,), seeds=3, steps=200, dtype="float64"
    )
    with jax.enable_x64(True):
        experiment = make_run(config, method)
        params = agent_params(config.agent, "float64")
        carry = jax.vmap(experiment.init, in_axes=(0, None))(seed_keys(0, 3), params)
        carry, _ = jax.vmap(experiment.advance, in_axes=(0, None, None))(carry, params, 200)
    counts = np.asarray(carry.agent.model.counts)
    assert counts.sum() == 3 * 200 and (counts[:, -1] == 0).all()
    predictors = carry.agent.predictors
    np.testing.assert_array_equal(np.asarray(predictors.counts), counts[:, :-1])
    b = np.asarray(predictors.b)
    assert (np.abs(b[..., :6]) <= counts[:, :-1]).all()
    assert ((b[..., :6] + counts[:, :-1]) % 2 == 0).all()  # n tries of +-1 sum to n mod 2
    np.testing.assert_array_equal(b[..., 6], b[..., :6].sum(axis=-1))


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_count_check_stops_at_the_dtypes_exact_integer_limit(dtype: str) -> None:
    limit = numerics.exact_count_limit(dtype)
    assert limit == {"float32": 2**24, "float64": 2**53}[dtype]
    assert np.asarray(limit - 1, dtype) + 1 == limit and np.asarray(limit, dtype) + 1 == limit
    counts = np.zeros((2, 4, 6))
    counts[1, 2, 3] = limit - 1
    numerics.check_counts("curiosity", counts, dtype, step=10)
    counts[1, 2, 3] = limit
    with pytest.raises(NumericsError) as error:
        numerics.check_counts("curiosity", counts, dtype, step=10, seed_ids=[7, 9])
    message = str(error.value)
    for part in ("curiosity", "seed 9", "height 2", "action 3", "step 10", f"below {limit}"):
        assert part in message
    assert ("dtype=float64" in message) == (dtype == "float32")


def test_finite_check_names_the_first_bad_seed_step_and_settings() -> None:
    distance = np.ones((3, 5))
    margin = np.ones((3, 5))
    numerics.check_finite("random", {"distance": distance}, 1.0, "float32")
    distance[2, 3] = np.inf
    margin[1, 4] = np.nan
    margin[0, 3] = np.nan
    with pytest.raises(NumericsError) as error:
        numerics.check_finite(
            "random",
            {"distance": distance, "margin_error": margin},
            np.array([0.5, 2.0, 3.0]),
            "float64",
            seed_ids=[10, 11, 12],
            first_step=251,
        )
    message = str(error.value)
    # step 3 is the first bad column; seed row 0 (margin) comes before row 2 (distance)
    for part in ("random", "margin_error=nan", "seed 10", "step 254", "agent.alpha=0.5"):
        assert part in message
    assert "dtype=float64" in message


def test_nonfinite_metrics_of_a_real_run_stop_it_naming_the_setting() -> None:
    """Params are data and skip the config's checks: alpha = 0 (what 1e-46 is in float32)
    makes A^-1 = I/0 and the step-0 distance NaN."""
    config = ExperimentConfig(methods=("random",), seeds=3, steps=20, chunk=10, trace_seeds=())
    params = agent_params(config.agent)._replace(alpha=jnp.asarray([1.0, 0.0, 1.0], "float32"))
    with pytest.raises(NumericsError) as error:
        run_batch(config, "random", progress=False, params=params, seed_ids=[5, 6, 7])
    message = str(error.value)
    for part in ("random", "distance=nan", "seed 6", "step 0", "agent.alpha=0, dtype=float32"):
        assert part in message


def _run(alpha: float, dtype: str = "float32", steps: int = 600, chunk: int = 100):
    config = ExperimentConfig(
        agent=AgentConfig(alpha=alpha),
        methods=("curiosity",),
        seeds=4,
        steps=steps,
        chunk=chunk,
        dtype=dtype,
        trace_seeds=(),
    )
    return run_batch(config, "curiosity", progress=False)


def test_float32_run_with_the_default_alpha_passes() -> None:
    result = _run(1.0)
    assert np.isfinite(result.records.distance).all()


@pytest.mark.parametrize(("alpha", "dtype"), [(1e-6, "float32"), (1e-46, "float64")])
def test_a_tiny_alpha_runs_with_the_precision_of_its_dtype(alpha: float, dtype: str) -> None:
    """The closed forms have no term that cancels at a small alpha: a float32 run at 1e-6 (which
    lost its distance to Sherman-Morrison rounding, 1504 for 5.9) and a float64 run at the end
    of float64's range finish, and each seed's last distance is the exact one of the same
    trajectory (its counts and label sums are integers: A_s^-1 b_s in rational arithmetic)."""
    config = ExperimentConfig(
        agent=AgentConfig(alpha=alpha), methods=("curiosity",), seeds=4, steps=600, dtype=dtype
    )
    with jax.enable_x64(dtype == "float64"):
        experiment = make_run(config, "curiosity")
        params = agent_params(config.agent, dtype)
        carry = jax.vmap(experiment.init, in_axes=(0, None))(seed_keys(0, 4), params)
        carry, records = jax.vmap(experiment.advance, in_axes=(0, None, None))(carry, params, 600)
    counts = np.asarray(carry.agent.predictors.counts).astype(int)
    b = np.asarray(carry.agent.predictors.b).astype(int)
    u = np.asarray(carry.true_model, np.float64)
    distance = np.zeros(len(counts))
    for seed, height in np.ndindex(counts.shape[:2]):
        w = exact.solve(counts[seed, height], b[seed, height], Fraction(alpha))
        distance[seed] += sum(
            (float(w_i) - u_i) ** 2 for w_i, u_i in zip(w, u[seed, height], strict=True)
        )
    got = np.asarray(records.distance[:, -1], np.float64)
    np.testing.assert_allclose(got, distance, rtol=1e-5 if dtype == "float32" else 1e-9)


@pytest.mark.parametrize("alpha", [1e-46, 1e39, 1e-30, 1e20])
def test_config_refuses_alpha_outside_float32_range(alpha: float) -> None:
    with pytest.raises(ConfigError) as error:
        from_mapping(ExperimentConfig, {"agent": {"alpha": alpha}, "dtype": "float32"})
    message = str(error.value)
    assert f"agent.alpha={alpha!r}" in message and "dtype=float32" in message
    low, high = params.alpha_range("float32")
    assert f"[{low:.3g}, {high:.3g}]" in message


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_alpha_range_ends_keep_the_first_update_in_the_normal_range(dtype: str) -> None:
    """At the ends of the range one Sherman-Morrison update from the prior is finite and its
    new entries normal; a factor HEADROOM beyond, it overflows (small alpha) or its new
    entries fall below the normal range (large alpha)."""
    low, high = params.alpha_range(dtype)
    check_alpha(low, dtype)
    check_alpha(high, dtype)
    tiny = np.finfo(dtype).tiny

    def first_update(alpha: float) -> np.ndarray:
        predictor = rls.rls(alpha, 7, dtype)
        x = world.features(jnp.int32(2), dtype)  # ones at 2 and 6
        return np.asarray(predictor.update(predictor.init(), x, jnp.asarray(1.0, dtype)).a_inv)

    with jax.enable_x64(dtype == "float64"):
        for alpha in (low, high):
            a_inv = first_update(alpha)
            assert np.isfinite(a_inv).all()
            assert abs(a_inv[2, 6]) >= tiny  # -1 / (alpha^2 (1 + 2/alpha)), zero in the prior
        assert not np.isfinite(first_update(low / params.HEADROOM)).all()
        assert abs(first_update(high * params.HEADROOM)[2, 6]) < tiny
    with pytest.raises(ConfigError):
        check_alpha(low * 0.99, dtype)
    with pytest.raises(ConfigError):
        check_alpha(high * 1.01, dtype)


def test_float64_range_admits_1e_minus_46() -> None:
    ExperimentConfig(agent=AgentConfig(alpha=1e-46), dtype="float64")


def test_grid_points_refuse_alpha_outside_the_dtype_range() -> None:
    from jaxcur.config import grid_points

    config = ExperimentConfig(methods=("curiosity",), seeds=2, steps=10, trace_seeds=())
    with pytest.raises(ConfigError) as error:
        grid_points(config, {"alpha": [1.0, 1e-46]})
    message = str(error.value)
    assert "grid.alpha=[1.0, 1e-46] is not allowed: its value 1e-46" in message
    assert "dtype=float32" in message


def test_n_blocks_bound() -> None:
    WorldConfig(n_blocks=MAX_BLOCKS)
    with pytest.raises(ConfigError) as error:
        WorldConfig(n_blocks=MAX_BLOCKS + 1)
    message = str(error.value)
    assert f"world.n_blocks={MAX_BLOCKS + 1}" in message and "compile" in message


def test_the_precision_experiment_prints_a_row_per_alpha(capsys: pytest.CaptureFixture) -> None:
    """experiments/precision.py (docs/design.md's table), small: every alpha's float32
    distance within 1e-5 of the exact one."""
    path = Path(__file__).parents[2] / "experiments" / "precision.py"
    spec = importlib.util.spec_from_file_location("precision", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.main(seeds=4, steps=100)
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| ")]
    assert rows[0].startswith("| alpha | mean distance, float32 | exact |")
    assert len(rows) == 1 + 6  # the header, then one row per alpha
    for row in rows[1:]:
        cells = [cell.strip() for cell in row.strip("|").split("|")]
        assert float(cells[4]) < 1e-5, row
