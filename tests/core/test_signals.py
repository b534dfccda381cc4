"""The signal interface and the signals of SPEC §5 against their NumPy references."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcur.config import ExperimentConfig
from jaxcur.core import signals
from jaxcur.core.agent import make_agent
from jaxcur.core.checks import ConfigError
from jaxcur.core.params import AgentConfig, WorldConfig, agent_params
from jaxcur.engine.experiment import run_batch
from jaxcur.reference import replay
from tests import entry

ROOT = Path(__file__).resolve().parents[2]
N = 4
EXPECTED = {
    "curiosity-expected": ("curiosity", AgentConfig(reward="expected")),
    "optimistic": ("optimistic", AgentConfig()),
    "info_gain": ("info_gain", AgentConfig()),
    "count": ("count", AgentConfig()),
    "true_progress": ("true_progress", AgentConfig(alpha=0.5)),
}
OBSERVED = {
    "curiosity": ("curiosity", AgentConfig()),
    "kl": ("kl", AgentConfig()),
    "error_reduction": ("error_reduction", AgentConfig(alpha=0.5)),
}


def _transitions(seed: int, steps: int) -> list[tuple[int, int, float, int]]:
    """Random (s, a, y, s') with repeats, so pairs are tried more than once."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        s, a = int(rng.integers(N)), int(rng.integers(3))  # few actions: repeated pairs
        out.append((s, a, float(rng.choice([-1.0, 1.0])), int(rng.integers(1, N + 1))))
    return out


def _replay(method: str, agent: AgentConfig, steps: int):
    """The JAX agent and the NumPy reference fed the same transitions; yields both tables
    before every transition and after the last."""
    with jax.enable_x64(True):
        true_model = np.random.default_rng(7).uniform(-1, 1, (N, 7))
        jax_agent = make_agent(N, agent, method, "float64")
        params = agent_params(agent, "float64")
        state = jax_agent.init(params, jnp.asarray(true_model))
        entry = signals.get(method)
        signal = entry.make(agent)
        table = jax.jit(
            lambda st: signal.table(signals.Learner(st.predictors, st.model), st.signal)
        )
        observe = jax.jit(jax_agent.observe)
        learner = replay.Learner(N, agent)
        ref = replay.SIGNALS[method](learner, agent, true_model)
        for s, a, y, s_next in _transitions(3, steps):
            yield np.asarray(table(state)), ref.table()
            state = observe(state, jnp.int32(s), jnp.int32(a), y > 0, jnp.int32(s_next), params)
            ref.update(s, a, y, s_next)
            learner.update(s, a, y, s_next, agent.transition_lr)
        yield np.asarray(table(state)), ref.table()


@pytest.mark.parametrize("variant", [*EXPECTED, *OBSERVED])
def test_table_matches_numpy_reference(variant: str) -> None:
    method, agent = (EXPECTED | OBSERVED)[variant]
    changed = 0
    previous = None
    for ours, theirs in _replay(method, agent, 40):
        assert ours.shape == (N + 1, 6)
        np.testing.assert_allclose(ours, theirs, rtol=1e-9, atol=1e-12)
        np.testing.assert_array_equal(ours[N], 0.0)  # R[N, :] = 0
        changed += previous is not None and not np.array_equal(previous, ours)
        previous = ours
    assert changed > 10, "the table should move as the agent learns"


@pytest.mark.parametrize("method", ["curiosity", "kl", "error_reduction"])
def test_untried_pairs_hold_the_value_of_a_first_try(method: str) -> None:
    """SPEC §5: an observed signal's untried pair holds what a first try at the prior
    realises, so a first try leaves its entry where it was."""
    agent = AgentConfig(alpha=0.7)
    tables = [ours for ours, _ in _replay(method, agent, 1)]
    s, a, _, _ = _transitions(3, 1)[0]
    np.testing.assert_allclose(tables[1][s, a], tables[0][s, a], rtol=1e-12)
    np.testing.assert_allclose(tables[0][:N], tables[0][0, 0], rtol=0)


def test_spec_closed_forms_at_the_prior() -> None:
    with jax.enable_x64(True):
        context = signals.Context(8, "float64", jnp.asarray(0.5), None)
        for method, expected in (
            ("kl", 2 / 10 * np.log(2 * 9 / 10) + 8 / 10 * np.log(9 / 10)),
            ("error_reduction", 1 - (0.5 / 2.5) ** 2),
            ("curiosity", np.sqrt(4.0) - np.sqrt(4.0 / 5.0)),
        ):
            state = signals.get(method).make(AgentConfig()).init(context)
            np.testing.assert_allclose(np.asarray(state.table)[:8], expected, rtol=1e-12)


@pytest.mark.parametrize("method", ["info_gain", "kl", "error_reduction", "count", "true_progress"])
def test_seed_alone_equals_seed_in_batch(method: str) -> None:
    """Float32, as the engine runs: a seed's bits do not depend on its batch. (Fixed seeds
    reproducing exactly, and every signal's trajectory, are checked by the replays in
    tests/engine/test_replay.py.)"""
    config = ExperimentConfig(
        world=WorldConfig(n_blocks=4), methods=(method,), seeds=24, steps=80, chunk=80
    )
    batch = run_batch(config, method, progress=False)
    alone = run_batch(config, method, progress=False, seed_ids=[17])
    for name, field in alone.records._asdict().items():
        np.testing.assert_array_equal(field[0], getattr(batch.records, name)[17])
    assert len(np.unique(batch.records.action[:, 5:], axis=0)) > 1  # seeds differ


def test_unknown_method_lists_the_registered_signals() -> None:
    with pytest.raises(ConfigError) as error:
        ExperimentConfig(methods=("curiousity",))
    message = str(error.value)
    assert "methods='curiousity'" in message
    for name in signals.BUILTIN:
        assert repr(name) in message
    with pytest.raises(ConfigError, match="plugins: cannot import 'no_such_module'"):
        ExperimentConfig(methods=("curiosity",), plugins=("no_such_module",))


def test_registration_rules() -> None:
    with pytest.raises(ValueError, match="kind='sometimes'"):
        signals.register("odd", lambda config: None, kind="sometimes")
    with pytest.raises(
        ValueError, match=r"'kl' is already registered by jaxcur\.core\.signals\.kl"
    ):
        signals.register("kl", lambda config: None, kind="observed")
    assert signals.BUILTIN == (
        "random",
        "optimistic",
        "curiosity",
        "info_gain",
        "kl",
        "error_reduction",
        "count",
        "true_progress",
    )
    assert all(signals.get(name).cite for name in signals.BUILTIN)
    assert [n for n in signals.BUILTIN if signals.get(n).oracle] == ["true_progress"]


def test_true_progress_needs_the_true_model() -> None:
    agent = make_agent(N, AgentConfig(), "true_progress")
    with pytest.raises(ConfigError, match="true model"):
        agent.init(agent_params(AgentConfig()))


def test_plugin_signal_runs_and_its_source_is_part_of_the_identity(tmp_path: Path) -> None:
    sys.path.insert(0, str(tmp_path))
    try:
        module = tmp_path / "my_signal.py"
        text = (ROOT / "tests" / "plugins" / "surprise.py").read_text()
        module.write_text(text.replace('"surprise"', '"my_surprise"'))
        config = ExperimentConfig(
            world=WorldConfig(n_blocks=4),
            methods=("my_surprise",),
            plugins=("my_signal",),
            seeds=3,
            steps=20,
        )
        result = run_batch(config, "my_surprise", progress=False)
        assert result.records.state.shape == (3, 20)
        first = signals.sources(["my_surprise", "curiosity"])
        assert list(first) == ["my_surprise"]
        assert first["my_surprise"].startswith("my_signal sha256:")
        module.write_text(module.read_text() + "\n# edited\n")
        assert signals.sources(["my_surprise"]) != first
    finally:
        sys.path.remove(str(tmp_path))


def _fig5(tmp_path: Path, *args: str) -> entry.Done:
    """jaxcur-fig5 in this process (`tests.entry`), writing into `tmp_path`."""
    return entry.run("fig5", *args, f"hydra.run.dir={tmp_path}", "progress=false", cwd=ROOT)


@pytest.fixture
def outside_plugin(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[str]:
    """tests/plugins/surprise.py as a module of its own outside the package, importable
    from sys.path as PYTHONPATH would make it (`outside_plugin`, registering
    "outside_surprise": this process may hold tests.plugins.surprise's "surprise" already)."""
    folder = tmp_path / "plugins"
    folder.mkdir()
    text = (ROOT / "tests" / "plugins" / "surprise.py").read_text()
    (folder / "outside_plugin.py").write_text(text.replace('"surprise"', '"outside_surprise"'))
    monkeypatch.syspath_prepend(str(folder))
    yield "outside_plugin"
    sys.modules.pop("outside_plugin", None)


def test_fig5_runs_a_signal_from_outside_the_package(tmp_path: Path, outside_plugin: str) -> None:
    import pandas as pd

    done = _fig5(
        tmp_path / "run",
        f"plugins=[{outside_plugin}]",
        "methods=[outside_surprise,curiosity]",
        "seeds=4",
        "steps=30",
        "world.n_blocks=4",
    )
    assert done.returncode == 0, done.stderr
    curves = pd.read_csv(tmp_path / "run" / "curves.csv")
    assert list(pd.unique(curves["method"])) == ["outside_surprise", "curiosity"]
    assert "outside_surprise: tests" not in done.stdout + done.stderr
    config = (tmp_path / "run" / "config.yaml").read_text()
    assert "signal_sources" in config and "outside_surprise: outside_plugin sha256:" in config


def test_fig5_refuses_an_unknown_signal_naming_the_registered_ones(tmp_path: Path) -> None:
    done = _fig5(tmp_path / "run", "methods=[curiosity,surprize]")
    assert done.returncode == 2
    assert "methods='surprize' is not allowed: expected a registered signal" in done.stderr
    assert "'error_reduction'" in done.stderr and "'true_progress'" in done.stderr
    assert not any((tmp_path / "run").rglob("*")), "a refused config writes nothing"


def test_the_docs_show_the_plugin_the_tests_run() -> None:
    docs = (ROOT / "docs" / "signals.md").read_text()
    section = docs[docs.index("## Add your own signal") :]
    code = section[section.index("```python\n") + len("```python\n") :]
    code = code[: code.index("```")]
    assert code == (ROOT / "tests" / "plugins" / "surprise.py").read_text()
    assert len(code.splitlines()) < 40


def _broken(config: AgentConfig) -> signals.Signal:
    """A signal whose table turns NaN once five transitions have been seen."""

    def table(learner: signals.Learner) -> jnp.ndarray:
        seen = jnp.sum(learner.model.counts)
        return jnp.where(seen >= 5, jnp.nan, 1.0) * jnp.ones(learner.model.counts.shape)

    return signals.expected(table)


def test_a_non_finite_reward_table_stops_the_run_naming_the_step() -> None:
    from jaxcur.engine.numerics import NumericsError

    signals.register("broken", _broken, kind="expected", cite="a test's NaN signal")
    config = ExperimentConfig(
        world=WorldConfig(n_blocks=3), methods=("broken",), seeds=3, steps=12, chunk=12
    )
    with pytest.raises(NumericsError, match=r"'broken' held a non-finite value at seed 0, step 6"):
        run_batch(config, "broken", progress=False)
