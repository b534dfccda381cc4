"""A plug-in signal's reward table is checked when it is first traced; the expected-kind
plug-in of docs/signals.md (tests/plugins/variance.py) runs and means what it says."""

from __future__ import annotations

import importlib

import jax.numpy as jnp
import numpy as np
import pytest

from jaxcur.config import ExperimentConfig
from jaxcur.core import signals
from jaxcur.engine.experiment import run_batch


def _config(method: str, **kwargs) -> ExperimentConfig:
    from jaxcur.core.params import WorldConfig

    fields = {"seeds": 2, "steps": 6, "chunk": 6, "trace_seeds": (0,)} | kwargs
    return ExperimentConfig(world=WorldConfig(n_blocks=3), methods=(method,), **fields)


def _register_once(name: str, table) -> None:
    if name not in signals.names():
        signals.register(name, lambda config: signals.expected(table), kind="expected")


def test_a_table_without_the_absorbing_row_is_refused_naming_with_absorbing_row() -> None:
    _register_once("no_absorbing_row", lambda learner: jnp.zeros((3, 6)))
    with pytest.raises(ValueError) as error:
        run_batch(_config("no_absorbing_row"), "no_absorbing_row", progress=False)
    message = str(error.value)
    assert "signal 'no_absorbing_row'" in message and "[3, 6] float32" in message
    assert "expected [4, 6] floats" in message and "with_absorbing_row" in message


def test_a_table_of_another_shape_or_of_integers_is_refused() -> None:
    _register_once("wide_table", lambda learner: jnp.zeros((4, 7)))
    _register_once("int_table", lambda learner: jnp.zeros((4, 6), jnp.int32))
    with pytest.raises(ValueError, match=r"'wide_table': its reward table is \[4, 7\]"):
        run_batch(_config("wide_table"), "wide_table", progress=False)
    with pytest.raises(ValueError, match=r"'int_table': its reward table is \[4, 6\] int32"):
        run_batch(_config("int_table"), "int_table", progress=False)


def test_the_expected_kind_plugin_of_the_docs_plans_on_the_predictive_variance() -> None:
    importlib.import_module("tests.plugins.variance")
    assert signals.get("variance").kind == "expected"
    config = _config("variance", plugins=("tests.plugins.variance",))
    result = run_batch(config, "variance", progress=False, trace=[0])
    reward = np.asarray(result.tables.reward[0, 0])  # before any data: A^-1 = I / alpha
    alpha = config.agent.alpha
    np.testing.assert_allclose(reward[:-1], np.full((3, 6), 2.0 / alpha), rtol=1e-6)
    np.testing.assert_array_equal(reward[-1], 0.0)
    # a tried pair's variance drops: the table is recomputed from the learner every step
    s, a = int(result.records.state[0, 0]), int(result.records.action[0, 0])
    assert np.asarray(result.tables.reward[0, 1])[s, a] < 2.0 / alpha
