"""Numerics are checked, not hoped for: the RLS reconstruction, the runtime checks and the
config's alpha and n_blocks bounds."""

from __future__ import annotations

import re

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


def _plain_rls_matrix(states: np.ndarray, actions: np.ndarray, n_blocks: int, alpha: float):
    """A_s accumulated explicitly, one sample at a time (the integer sums first, so that
    both sides round alike)."""
    gram = np.zeros((n_blocks, 7, 7))
    for s, action in zip(states, actions, strict=True):
        x = np.zeros(7)
        x[action], x[6] = 1.0, 1.0
        gram[s] += np.outer(x, x)
    return alpha * np.eye(7) + gram


def test_features_are_the_worlds() -> None:
    expected = np.stack([np.asarray(world.features(a, "float32")) for a in range(6)])
    np.testing.assert_array_equal(numerics.features(), expected)


@pytest.mark.parametrize("alpha", [1e-6, 0.3, 1.0, 100.0])
def test_matrix_from_counts_equals_explicit_accumulation(alpha: float) -> None:
    rng = np.random.default_rng(0)
    n_blocks = 5
    for _ in range(5):
        steps = rng.integers(0, 300)
        states = rng.integers(0, n_blocks, steps)
        actions = rng.integers(0, 6, steps)
        counts = np.zeros((n_blocks + 1, 6), np.int32)
        np.add.at(counts, (states, actions), 1)
        explicit = _plain_rls_matrix(states, actions, n_blocks, alpha)
        np.testing.assert_array_equal(numerics.rls_matrix(counts, alpha), explicit)


def test_residual_is_that_of_the_rebuilt_matrix() -> None:
    rng = np.random.default_rng(2)
    counts = rng.integers(0, 1000, (4, 6, 6))
    alpha = np.array([1e-6, 0.1, 1.0, 1e4])
    a_inv = rng.standard_normal((4, 5, 7, 7)).astype(np.float32)
    product = numerics.rls_matrix(counts, alpha) @ a_inv.astype(np.float64)
    expected = np.abs(product - np.eye(7)).max(axis=(-2, -1))
    np.testing.assert_allclose(numerics.inverse_residual(a_inv, counts, alpha), expected, 1e-12)


def test_residual_of_the_true_inverse_is_rounding_and_of_a_wrong_one_is_not() -> None:
    rng = np.random.default_rng(1)
    counts = rng.integers(0, 50, (3, 5, 6))  # 3 seeds, N = 4
    alpha = np.array([0.1, 1.0, 10.0])
    a_inv = np.linalg.inv(numerics.rls_matrix(counts, alpha))
    assert numerics.inverse_residual(a_inv, counts, alpha).max() < 1e-12
    counts[1, 2, 3] += 1  # one update the inverse never saw
    residual = numerics.inverse_residual(a_inv, counts, alpha)
    assert residual[1, 2] > 0.01
    assert np.delete(residual.reshape(-1), 1 * 4 + 2).max() < 1e-12
    a_inv[0, 0, 0, 0] = np.nan
    assert numerics.inverse_residual(a_inv, counts, alpha)[0, 0] == np.inf


@pytest.mark.parametrize("method", ["random", "optimistic", "curiosity"])
def test_counts_are_the_predictor_updates_of_every_method(method: str) -> None:
    """In float64 the kept inverse is the inverse of A rebuilt from the counts, to rounding:
    one update not counted (or counted and not made) would leave a residual of order 1."""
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
    residual = numerics.inverse_residual(np.asarray(carry.agent.predictors.a_inv), counts, 1.0)
    assert residual.max() < 1e-10


def test_precision_check_names_the_seed_height_and_settings() -> None:
    counts = np.zeros((2, 4, 6), np.int32)
    a_inv = np.stack([np.eye(7)] * 3)[None].repeat(2, axis=0)  # alpha = 1, no data
    numerics.check_precision("curiosity", a_inv, counts, 1.0, "float32", step=10)
    counts[1, 2, 0] = 5  # five updates the inverse never saw: residual 5
    with pytest.raises(NumericsError) as error:
        numerics.check_precision(
            "curiosity", a_inv, counts, [1.0, 1.0], "float32", step=10, seed_ids=[7, 9]
        )
    message = str(error.value)
    for part in ("curiosity", "seed 9", "height 2", "step 10", "agent.alpha=1", "dtype=float32"):
        assert part in message
    assert "dtype=float64" in message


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


def _stopped_at(message: str) -> int:
    return int(re.search(r"step (\d+)", message).group(1))


def test_float32_run_with_the_default_alpha_passes() -> None:
    result = _run(1.0)
    assert np.isfinite(result.records.distance).all()


def test_float32_run_with_a_tiny_alpha_stops_at_the_first_bad_chunk() -> None:
    """alpha=1e-6 in float32: max |A A^-1 - I| passes 1 after about 150 steps (4 seeds)."""
    with pytest.raises(NumericsError) as error:
        _run(1e-6)
    message = str(error.value)
    for part in ("lost precision", "agent.alpha=1e-06", "dtype=float32", "dtype=float64"):
        assert part in message
    step = _stopped_at(message)
    assert step % 100 == 0 and step < 600, message  # a chunk end, before the run's end


def test_float64_run_with_an_alpha_below_its_precision_stops() -> None:
    """1e-46 passes float64's config range (it is representable) but not the runtime check."""
    config = ExperimentConfig(agent=AgentConfig(alpha=1e-46), dtype="float64")
    with pytest.raises(NumericsError) as error:
        _run(config.agent.alpha, "float64", steps=20, chunk=10)
    message = str(error.value)
    assert "agent.alpha=1e-46, dtype=float64" in message
    assert _stopped_at(message) == 10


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
    assert "agent.alpha=1e-46" in str(error.value) and "dtype=float32" in str(error.value)


def test_n_blocks_bound() -> None:
    WorldConfig(n_blocks=MAX_BLOCKS)
    with pytest.raises(ConfigError) as error:
        WorldConfig(n_blocks=MAX_BLOCKS + 1)
    message = str(error.value)
    assert f"world.n_blocks={MAX_BLOCKS + 1}" in message and "compile" in message
