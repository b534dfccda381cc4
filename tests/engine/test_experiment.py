"""The whole experiment: determinism, batching, chunking, tracing, compilation (the JAX run
against the NumPy reference: tests/engine/test_replay.py)."""

from __future__ import annotations

import dataclasses
import gc
import logging
import tracemalloc

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcur.config import ExperimentConfig
from jaxcur.core.params import AgentConfig, WorldConfig, agent_params
from jaxcur.engine.experiment import (
    BatchResult,
    StepRecord,
    bucket_size,
    join_pieces,
    make_run,
    pad_seeds,
    run_batch,
    seed_keys,
    stream_batch,
)

TRAJECTORY = ("state", "action", "outcome", "next_state")


# The float32 checks share one shape where they can, so the session compiles it once: 8 seeds
# x 150 steps in chunks of 38 (4 chunks, the last overrunning the run by 2 masked steps).
SHARED = {"methods": ("curiosity",), "seeds": 8, "steps": 150, "chunk": 40}


def _float32_config(**overrides) -> ExperimentConfig:
    return ExperimentConfig(**(SHARED | overrides))


def test_max_height_none_equals_max_height_n_blocks() -> None:
    config = _float32_config(world=WorldConfig(n_blocks=5))
    capped = dataclasses.replace(config, world=WorldConfig(n_blocks=5, max_height=5))
    for method in ("curiosity", "random"):
        plain = run_batch(config, method, progress=False, trace=True)
        same = run_batch(capped, method, progress=False, trace=True)
        np.testing.assert_array_equal(plain.initial, same.initial)
        for a, b in zip(
            jax.tree.leaves((plain.records, plain.tables)),
            jax.tree.leaves((same.records, same.tables)),
            strict=True,
        ):
            np.testing.assert_array_equal(a, b)


def test_max_height_below_n_blocks_shrinks_the_agent() -> None:
    config = _float32_config(world=WorldConfig(n_blocks=5, max_height=3))
    result = run_batch(config, "curiosity", progress=False, seed_ids=[0], trace=True)
    assert result.records.state.max() < 3 and result.records.next_state.max() <= 3
    assert result.tables.learning_progress.shape == (1, 151, 4, 6)
    assert result.tables.p_stable.shape == (1, 151, 3, 6)
    uncapped = run_batch(
        dataclasses.replace(config, world=WorldConfig(n_blocks=5)), "curiosity", progress=False
    )
    assert uncapped.records.state.max() >= 3  # the cap, not the run, kept the agent low


def test_same_seed_same_result() -> None:
    config = _float32_config(seed=11)
    first = run_batch(config, "curiosity", progress=False)
    second = run_batch(config, "curiosity", progress=False)
    for a, b in zip(first.records, second.records, strict=True):
        np.testing.assert_array_equal(a, b)
    other = run_batch(dataclasses.replace(config, seed=12), "curiosity", progress=False)
    assert not np.array_equal(first.records.action, other.records.action)


def test_seed_alone_equals_seed_in_batch_of_256() -> None:
    config = _float32_config(seeds=256)  # two groups of 128 seeds
    batch = run_batch(config, "curiosity", progress=False)
    for i in (0, 101, 255):
        alone = run_batch(config, "curiosity", progress=False, seed_ids=[i])
        np.testing.assert_array_equal(alone.initial[0], batch.initial[i])
        for name, field in alone.records._asdict().items():
            np.testing.assert_array_equal(field[0], getattr(batch.records, name)[i])


def test_unbatched_run_follows_the_same_trajectory() -> None:
    config = _float32_config()
    batch = run_batch(config, "curiosity", progress=False)
    run = jax.jit(make_run(config, "curiosity").run)
    initial, records = run(seed_keys(config.seed, [2])[0], agent_params(config.agent))
    for name in TRAJECTORY:
        np.testing.assert_array_equal(
            np.asarray(getattr(records, name)), getattr(batch.records, name)[2]
        )
    np.testing.assert_allclose(
        np.asarray(records.margin_error), batch.records.margin_error[2], rtol=1e-6
    )
    np.testing.assert_allclose(np.asarray(initial), batch.initial[2], rtol=1e-6)


def test_chunking_does_not_change_results() -> None:
    config = _float32_config()  # chunks of 38, the last masked past the run's end
    whole = run_batch(dataclasses.replace(config, chunk=150), "curiosity", progress=False)
    chunked = run_batch(config, "curiosity", progress=False)
    for a, b in zip(whole.records, chunked.records, strict=True):
        np.testing.assert_array_equal(a, b)


def test_long_run_stays_finite_and_positive_definite() -> None:
    config = ExperimentConfig(methods=("curiosity",), seeds=4, steps=10_000)
    experiment = make_run(config, "curiosity")
    params = agent_params(config.agent)

    @jax.jit
    def final(keys: jax.Array) -> tuple:
        carry = jax.vmap(experiment.init, in_axes=(0, None))(keys, params)
        return jax.vmap(experiment.advance, in_axes=(0, None, None))(carry, params, config.steps)

    carry, records = final(seed_keys(config.seed, config.seeds))
    for leaf in jax.tree.leaves((carry.agent, records)):
        if jnp.issubdtype(leaf.dtype, jnp.floating):
            assert np.isfinite(np.asarray(leaf)).all()
    a_inv = np.asarray(carry.agent.predictors.a_inv)
    assert a_inv.dtype == np.float32
    np.testing.assert_array_equal(a_inv, np.swapaxes(a_inv, -1, -2))
    assert np.linalg.eigvalsh(a_inv.astype(np.float64)).min() > 0
    assert records.state.max() >= 3, "a long curious run should climb past height 2"


def test_each_chunk_shape_compiles_once(caplog: pytest.LogCaptureFixture) -> None:
    config = _float32_config(seeds=3, steps=50, chunk=16)  # 4 chunks, the last one masked
    with jax.log_compiles(), caplog.at_level(logging.WARNING):
        result = run_batch(config, "optimistic", progress=False)
    compiled = [r.getMessage() for r in caplog.records if "advance" in r.getMessage()]
    compiled = [m for m in compiled if m.lower().startswith("compiling")]
    assert len(compiled) == 1, compiled
    assert result.records.state.shape == (3, 50)


def test_the_job_says_what_it_compiles_and_when_it_was_loaded(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """Before a program's first chunk the log names it, then says whether XLA compiled it or
    it came from the persistent compile cache (on in the tests: conftest.py); a program
    already built in this process says nothing."""
    from jaxcur.engine import experiment

    config = _float32_config(world=WorldConfig(n_blocks=3), seeds=2, steps=6, chunk=6)

    def messages() -> list[str]:
        with caplog.at_level(logging.INFO, logger="jaxcur.engine.experiment"):
            caplog.clear()
            run_batch(config, "random", progress=False)
        return [r.getMessage() for r in caplog.records if r.name == "jaxcur.engine.experiment"]

    def forget() -> None:  # as a new process would: no program, no executable in memory
        experiment._PROGRAMS.clear()
        experiment._COMPILED.clear()

    forget()
    first = messages()
    n = 32 * len(experiment.seed_devices())  # 2 seeds padded to a bucket of 32 a device
    assert first[0] == f"random: compiling the step for {n} seeds (32 a device) x 6 steps a chunk"
    assert len(first) == 2 and first[1].startswith("random: step ")  # compiled, or loaded
    forget()
    again = messages()
    assert again[0] == first[0]
    assert again[1].startswith("random: step loaded from the compile cache in ")
    assert messages() == []  # built in this process: nothing to say


def test_a_batch_of_a_program_already_built_compiles_nothing(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """run_batch keeps its programs per process: another base seed or other numeric
    hyperparameters (data: AgentParams) reuse the program, and give their own results."""
    config = _float32_config()
    first = run_batch(config, "curiosity", progress=False)
    other = dataclasses.replace(config, seed=5, agent=AgentConfig(alpha=0.5, gamma=0.8))
    with jax.log_compiles(), caplog.at_level(logging.WARNING):
        again = run_batch(other, "curiosity", progress=False)
    programs = [r.getMessage() for r in caplog.records if r.getMessage().startswith("Compiling")]
    assert not [m for m in programs if "advance" in m or "init" in m], programs
    assert not np.array_equal(first.records.action, again.records.action)
    alone = run_batch(other, "curiosity", progress=False, seed_ids=[6])
    for name, field in alone.records._asdict().items():
        np.testing.assert_array_equal(field[0], getattr(again.records, name)[6])


def test_a_shorter_run_is_the_start_of_a_longer_one_and_compiles_nothing(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """The run's end is data (the carry's `end`): a run of 114 steps (3 chunks of 38) uses the
    program of the 150-step run (4 chunks of 38) and gives its first 114 steps."""
    config = _float32_config()
    longer = run_batch(config, "curiosity", progress=False)
    with jax.log_compiles(), caplog.at_level(logging.WARNING):
        shorter = run_batch(dataclasses.replace(config, steps=114), "curiosity", progress=False)
    programs = [r.getMessage() for r in caplog.records if r.getMessage().startswith("Compiling")]
    assert not [m for m in programs if "advance" in m or "init" in m], programs
    np.testing.assert_array_equal(shorter.initial, longer.initial)
    for a, b in zip(shorter.records, longer.records, strict=True):
        assert a.shape == (8, 114)
        np.testing.assert_array_equal(a, b[:, :114])


def test_batches_are_padded_to_buckets_of_seeds() -> None:
    assert [bucket_size(n) for n in (1, 24, 32, 33, 64, 65, 128)] == [32, 32, 32, 64, 64, 128, 128]
    assert [bucket_size(n) for n in (129, 250, 256, 257)] == [256, 256, 256, 384]
    params = agent_params(AgentConfig())
    ids, padded = pad_seeds(np.array([5, 2]), params, n_devices=2)
    np.testing.assert_array_equal(ids, [5, 2, *range(6, 68)])  # 2 devices x 32
    assert np.shape(padded.alpha) == (64,)


def test_record_fields_have_their_ranges() -> None:
    config = _float32_config(methods=("random",))
    records: StepRecord = run_batch(config, "random", progress=False).records
    n = config.world.n_blocks
    assert records.state.min() >= 0 and records.state.max() < n
    assert set(np.unique(records.action)) <= set(range(6))
    assert set(np.unique(records.outcome)) == {-1, 1}
    floor = records.state == 0
    np.testing.assert_array_equal(records.next_state[floor], 1)
    up = (records.state > 0) & (records.outcome > 0)
    np.testing.assert_array_equal(records.next_state[up], records.state[up] + 1)
    down = (records.state > 0) & (records.outcome < 0)
    assert (records.next_state[down] >= 1).all()
    assert (records.next_state[down] <= records.state[down]).all()


def test_traced_seed_keeps_its_run_and_records_its_tables() -> None:
    config = _float32_config()
    batch = run_batch(config, "curiosity", progress=False)
    traced = run_batch(config, "curiosity", progress=False, seed_ids=[4], trace=True)
    for name, field in traced.records._asdict().items():
        np.testing.assert_array_equal(field[0], getattr(batch.records, name)[4])
    progress, p_stable = traced.tables.learning_progress[0], traced.tables.p_stable[0]
    n = config.world.n_blocks
    assert progress.shape == (151, n + 1, 6) and p_stable.shape == (151, n, 6)
    v0 = 2.0 / config.agent.alpha  # x^T A^-1 x before any data
    np.testing.assert_allclose(progress[0, :n], np.sqrt(v0) - np.sqrt(v0 / (1 + v0)), rtol=1e-6)
    np.testing.assert_array_equal(progress[:, n], 0.0)
    np.testing.assert_array_equal(p_stable[0], 0.5)
    s, a = batch.records.state[4, 0], batch.records.action[4, 0]
    assert progress[1, s, a] < progress[0, s, a]  # trying a pair lowers its progress
    # a try changes only its own height's progress (step 0's table comes from the init
    # program, which may round the same closed form an ulp apart; later steps from one)
    others = np.delete(np.arange(n), s)
    np.testing.assert_allclose(progress[1, others], progress[0, others], rtol=1e-6)
    for t in range(1, 150):
        others = np.delete(np.arange(n + 1), batch.records.state[4, t])
        np.testing.assert_array_equal(progress[t + 1, others], progress[t, others])
    assert (p_stable >= 0).all() and (p_stable <= 1).all()
    # the reward planned on (observed LP, the default): at the prior LP until a pair is
    # tried, and each step changes at most the pair tried (SPEC §2; the paper's Fig. 7 left)
    reward = traced.tables.reward[0]
    np.testing.assert_allclose(reward[0, :n], progress[0, :n], rtol=1e-6)
    drops = 0
    for t in range(config.steps):
        s, a = batch.records.state[4, t], batch.records.action[4, t]
        changed = np.argwhere(reward[t + 1] != reward[t])
        assert all((h, b) == (s, a) for h, b in changed), t
        drops += len(changed) == 1 and reward[t + 1, s, a] < reward[t, s, a]
    assert drops > 10


def test_traced_tables_are_the_same_in_any_batch() -> None:
    """Seeds traced inside a batch record the tables they record traced alone, in the order
    asked, and tracing leaves every seed's records as they are (several groups and devices:
    tests/engine/test_devices.py)."""
    config = _float32_config()
    plain = run_batch(config, "curiosity", progress=False)
    traced = run_batch(config, "curiosity", progress=False, trace=[7, 0, 3, 4])
    assert traced.traced == (7, 0, 3, 4)
    for a, b in zip(plain.records, traced.records, strict=True):
        np.testing.assert_array_equal(a, b)
    for k, seed in enumerate(traced.traced):
        alone = run_batch(config, "curiosity", progress=False, seed_ids=[seed], trace=True)
        for a, b in zip(alone.tables, traced.tables, strict=True):
            np.testing.assert_array_equal(a[0], b[k])


def test_stream_batch_hands_over_each_chunk_in_step_order() -> None:
    """Four chunks of 38 steps (the last cut to the run's 150), each checked and handed
    over; joined, they are the run of one chunk, and traced, `run_batch`'s tables."""
    config = _float32_config()
    pieces: list[BatchResult] = []
    assert stream_batch(config, "curiosity", pieces.append, progress=False) is None
    assert [p.start for p in pieces] == [0, 38, 76, 114]
    assert [p.records.state.shape for p in pieces] == [(8, 38)] * 3 + [(8, 36)]
    whole = run_batch(dataclasses.replace(config, chunk=150), "curiosity", progress=False)
    joined = join_pieces(pieces)
    np.testing.assert_array_equal(joined.initial, whole.initial)
    for a, b in zip(joined.records, whole.records, strict=True):
        np.testing.assert_array_equal(a, b)
    traced: list[BatchResult] = []
    stream_batch(config, "curiosity", traced.append, progress=False, trace=[7, 0, 3, 4])
    assert [p.first_step for p in traced] == [0, 39, 77, 115]
    assert [p.tables.reward.shape[1] for p in traced] == [39, 38, 38, 36]
    batch = run_batch(config, "curiosity", progress=False, trace=[7, 0, 3, 4])
    for a, b in zip(join_pieces(traced).tables, batch.tables, strict=True):
        np.testing.assert_array_equal(a, b)


def _peak_bytes(work) -> int:
    """The most memory `work()` held at once above what was held before (tracemalloc:
    NumPy's arrays and Python's objects)."""
    gc.collect()
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        work()
        return tracemalloc.get_traced_memory()[1] - before
    finally:
        tracemalloc.stop()


def test_a_streamed_run_holds_one_chunk_whatever_its_steps() -> None:
    """4 and 16 chunks of 38 steps (one program): streamed, the peak does not grow by the
    12 chunks' records that `run_batch` holds and joins."""
    short, long = (_float32_config(steps=38 * k) for k in (4, 16))
    for config in (short, long):  # compiled and warm before measuring
        stream_batch(config, "curiosity", lambda piece: None, progress=False)
    extra = sum(x.nbytes for x in run_batch(long, "curiosity", progress=False).records)
    extra -= sum(x.nbytes for x in run_batch(short, "curiosity", progress=False).records)
    streamed = [
        _peak_bytes(lambda c=c: stream_batch(c, "curiosity", lambda piece: None, progress=False))
        for c in (short, long)
    ]
    kept = [
        _peak_bytes(lambda c=c: run_batch(c, "curiosity", progress=False)) for c in (short, long)
    ]
    assert kept[1] - kept[0] > extra  # the measure sees the records
    assert streamed[1] - streamed[0] < extra / 4, (streamed, extra)


def test_trace_slots_place_each_traced_row_in_its_group() -> None:
    from jaxcur.engine.experiment import group_size, trace_slots

    n_local, n_devices = 250, 2  # groups of 125: rows 0-124, 125-249, 250-374, 375-499
    assert group_size(n_local) == 125
    rows = [0, 130, 499, 375, 131]
    slots, where = trace_slots(rows, n_local, n_devices)
    assert slots.shape == (4, 2)
    np.testing.assert_array_equal(slots, [[0, 0], [5, 6], [0, 0], [124, 0]])
    np.testing.assert_array_equal(where, [[0, 0], [1, 0], [3, 0], [3, 1], [1, 1]])
    np.testing.assert_array_equal(slots[where[:, 0], where[:, 1]], np.array(rows) % 125)


def test_a_seed_outside_the_batch_cannot_be_traced() -> None:
    with pytest.raises(ValueError, match=r"traced seeds \[7\] are not in the batch"):
        run_batch(_float32_config(seeds=4, steps=10), "curiosity", progress=False, trace=[7])


def _same_bits(a: object, b: object) -> None:
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def _family_against_alone(methods: tuple[str, ...]) -> None:
    """Each method of a job runs the job's one program (`experiment.family`), with the bits
    of its own program: records, traced tables and step-0 metrics."""
    from jaxcur.engine import experiment

    config = ExperimentConfig(
        methods=methods, world=WorldConfig(n_blocks=3), seeds=5, steps=30, chunk=30
    )
    for method in methods:
        assert experiment.family(config, method) == methods
        shared = run_batch(config, method, progress=False, trace=[1, 3])
        alone_config = dataclasses.replace(config, methods=(method,))
        assert experiment.family(alone_config, method) == (method,)
        alone = run_batch(alone_config, method, progress=False, trace=[1, 3])
        _same_bits(shared.initial, alone.initial)
        _same_bits(shared.records, alone.records)
        _same_bits(shared.tables, alone.tables)


def test_a_job_compiles_one_program_for_its_methods(caplog: pytest.LogCaptureFixture) -> None:
    """The job's methods share one program: the first names them all and compiles, the
    others compile nothing; and each gets the bits of its own program (a planner skipped
    for `random`, the observed, expected and KL signal states side by side)."""
    from jaxcur.engine import experiment

    methods = ("random", "optimistic", "curiosity", "kl")
    config = ExperimentConfig(
        methods=methods, world=WorldConfig(n_blocks=3), seeds=2, steps=8, chunk=8
    )
    experiment._PROGRAMS.clear()
    experiment._COMPILED.clear()
    with caplog.at_level(logging.INFO, logger="jaxcur.engine.experiment"):
        for method in methods:
            run_batch(config, method, progress=False)
    said = [r.getMessage() for r in caplog.records if r.name == "jaxcur.engine.experiment"]
    assert said[0].startswith(
        "random, optimistic, curiosity, kl: compiling one step for its 4 methods for "
    )
    assert len(said) == 2 and said[1].startswith("random, optimistic, curiosity, kl: step ")
    _family_against_alone(methods)


@pytest.mark.slow
def test_every_signal_in_one_program_gets_its_own_bits() -> None:
    """All of SPEC §5's signals in one program, each against its own."""
    from jaxcur.core import signals

    _family_against_alone(tuple(signals.names()))
