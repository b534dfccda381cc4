"""The batch experiment: one `lax.scan` over steps per seed, `jit(vmap(...))` over seeds.

`make_run(config, method) -> Run(init, advance, run)`: `run(key, params)` is the whole
experiment for one seed; `init` and `advance` split it so the host can scan in chunks and
show progress. Step t's randomness is `fold_in(key, t)`, so chunking, batching and the
batch size never change a seed's result.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from functools import partial
from operator import itemgetter
from typing import Any, NamedTuple, cast

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh
from jax.sharding import PartitionSpec as P
from tqdm.auto import tqdm

from jaxcur.config import ExperimentConfig
from jaxcur.core import metrics, rls, signals, world
from jaxcur.core.agent import AgentState, Tables, make_agent, tables
from jaxcur.core.constants import CURVE_METRICS
from jaxcur.core.params import AgentConfig, AgentParams, agent_params
from jaxcur.core.world import WorldNoise, WorldState
from jaxcur.engine import lowering, numerics
from jaxcur.engine.devices import seed_devices

SEED_GROUP = 128  # seeds a device advances together (see `batched`)
MIN_BUCKET = 32  # the fewest seeds a device's program is compiled for (see `bucket_size`)
MAX_PROGRAMS = 32  # batched programs `programs` keeps per process

log = logging.getLogger(__name__)
_PROGRAMS: OrderedDict[tuple, tuple[Callable, Callable]] = OrderedDict()  # (init, advance)
# the AgentConfig fields that are data (AgentParams), not part of a program: their defaults
NUMERIC_DEFAULTS = {name: getattr(AgentConfig(), name) for name in AgentParams._fields}


class Carry(NamedTuple):
    """The scan carry for one seed."""

    key: jax.Array  # [] typed key, root of the per-step keys
    true_model: jnp.ndarray  # [H, 7], u (H = world.max_height, default N; SPEC §1)
    world: WorldState
    agent: AgentState
    t: jnp.ndarray  # [] int32, steps done
    end: jnp.ndarray  # [] int32, the run's steps: steps from `end` on leave the carry as it is
    bad_reward: jnp.ndarray  # [] int32, the first step whose reward table was not finite; -1


class StepRecord(NamedTuple):
    """What one step did, SPEC §3."""

    state: jnp.ndarray  # [] int32, placement height s
    action: jnp.ndarray  # [] int32
    outcome: jnp.ndarray  # [] int8, +1 stable, -1 falling
    next_state: jnp.ndarray  # [] int32
    distance: jnp.ndarray  # [] after the step
    margin_error: jnp.ndarray  # [] after the step


class Run(NamedTuple):
    """One seed's experiment. `step`, `advance` and `tables` take the method last, as
    `which` (its index in `methods`, unbatched; default: the method `make_run` was given)."""

    # (key, params[, end]): the carry before step 0 of a run of `end` steps (default
    # config.steps); the end is data, so one program serves runs of any length
    init: Callable[..., Carry]
    # one step from the step's key; steps past the carry's `end` leave the carry as it is
    step: Callable[..., tuple[Carry, StepRecord]]
    advance: Callable[..., tuple[Carry, StepRecord]]
    run: Callable[[jax.Array, AgentParams], tuple[jnp.ndarray, StepRecord]]
    tables: Callable[..., Tables]
    methods: tuple[str, ...] = ()  # the methods the experiment runs, `which` indexes them


def seed_keys(base_seed: int, seed_ids: int | Sequence[int] | np.ndarray) -> jax.Array:
    """Seed i's key is fold_in(key(base_seed), i), whatever the batch it runs in.

    Args:
      base_seed: the config's `seed`.
      seed_ids: a count n (seeds 0..n-1) or the seed indices themselves.
    """
    ids = jnp.arange(seed_ids) if isinstance(seed_ids, int) else jnp.asarray(seed_ids)
    base = jax.random.key(base_seed)
    return jax.vmap(lambda i: jax.random.fold_in(base, i))(ids)


def split_seed_key(key: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(key of the true model, root of the per-step keys)."""
    key_model, key_steps = jax.random.split(key)
    return key_model, key_steps


def step_key(key_steps: jax.Array, t: jnp.ndarray) -> jax.Array:
    """The key of step t."""
    return jax.random.fold_in(key_steps, t)


def step_noise(key_t: jax.Array, n_blocks: int, dtype: str) -> tuple[WorldNoise, jnp.ndarray]:
    """All of one step's draws from its key (stream `sampling.STREAM`): the world's four
    (`world.noise_size`) and the agent's selection draw [], one uniform per choice, in one
    call to the generator. The height cap does not change them.
    """
    n_world = world.noise_size(n_blocks)
    uniform = jax.random.uniform(key_t, (n_world + 1,), dtype)
    return world.noise_from_uniform(uniform[:n_world], n_blocks), uniform[n_world]


def seed_draws(
    key: jax.Array, n_blocks: int, steps: int, dtype: str, max_height: int | None = None
) -> dict[str, jax.Array]:
    """Every draw seed `key` makes in `steps` steps (the true model is [H, 7], H =
    `max_height`, default N); pure, so it can be vmapped over seeds."""
    n_heights = n_blocks if max_height is None else max_height
    key_model, key_steps = split_seed_key(key)
    noise, select_noise = jax.vmap(lambda t: step_noise(step_key(key_steps, t), n_blocks, dtype))(
        jnp.arange(steps)
    )
    draws = {f"{name}_noise": value for name, value in noise._asdict().items()}
    return draws | {
        "select_noise": select_noise,
        "true_model": world.sample_true_model(key_model, n_heights, dtype),
    }


def replay_draws(
    key: jax.Array, n_blocks: int, steps: int, dtype: str, max_height: int | None = None
) -> dict[str, np.ndarray]:
    """`seed_draws` as host arrays, for `reference.run`."""
    draws = seed_draws(key, n_blocks, steps, dtype, max_height)
    return {name: np.asarray(value) for name, value in draws.items()}


def evaluate(agent: AgentState, true_model: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """(distance, margin_error) of the current predictors, their weights in closed form from
    the counts (`rls.weights`)."""
    w = rls.weights(agent.predictors)
    return metrics.distance(w, true_model), metrics.margin_error(w, true_model)


def make_run(config: ExperimentConfig, method: str, family: Sequence[str] = ()) -> Run:
    """Builds the pure one-seed experiment for `method` (sizes and method are static).

    With a `family` of methods (`method` among them), one experiment runs any of them,
    chosen by `which` at call time (`agent.make_agent` of several methods), with the bits
    of the method's own experiment; `method` is then the default `which`.

    Its draws compile with Threefry unrolled on CPU (`lowering.unroll_threefry`, set up here,
    before anything is traced): the same bits; `init` compiles in half the time.
    """
    lowering.unroll_threefry()
    n_blocks, max_height, dtype = config.world.n_blocks, config.world.max_height, config.dtype
    n_heights = config.world.heights  # H: the agent's placement heights (SPEC §1)
    floor_actions = config.world.floor_actions
    methods = tuple(family) or (method,)
    if method not in methods:
        raise ValueError(f"method {method!r} is not in the family {list(methods)}")
    agent = make_agent(n_heights, config.agent, methods, dtype)
    default = methods.index(method)

    def agent_tables(state: AgentState, which: jnp.ndarray | int = default) -> Tables:
        return tables(state, partial(agent.reward, which=which))

    def init(key: jax.Array, params: AgentParams, end: jnp.ndarray | int | None = None) -> Carry:
        key_model, key_steps = split_seed_key(key)
        end = config.steps if end is None else end
        true_model = world.sample_true_model(key_model, n_heights, dtype)
        return Carry(
            key=key_steps,
            true_model=true_model,
            world=world.init(n_blocks),
            agent=agent.init(params, true_model),
            t=jnp.zeros((), jnp.int32),
            end=jnp.asarray(end, jnp.int32),
            bad_reward=jnp.full((), -1, jnp.int32),
        )

    def step(
        carry: Carry, key_t: jax.Array, params: AgentParams, which: jnp.ndarray | int = default
    ) -> tuple[Carry, StepRecord]:
        noise, select_noise = step_noise(key_t, n_blocks, dtype)
        available = world.available_transitions(carry.world, max_height, floor_actions)
        agent_state, decision = agent.act(select_noise, carry.agent, available, params, which)
        s, a = decision.state, decision.action
        world_state, outcome = world.step(noise, carry.world, s, a, carry.true_model)
        agent_state = agent.observe(
            agent_state, s, a, outcome.stable, outcome.next_state, params, which
        )
        distance, margin_error = evaluate(agent_state, carry.true_model)
        record = StepRecord(
            state=s,
            action=a,
            outcome=jnp.where(outcome.stable, 1, -1).astype(jnp.int8),
            next_state=outcome.next_state,
            distance=distance,
            margin_error=margin_error,
        )
        # a signal's table that is not finite would plan on garbage: remember the first step
        finite = jnp.all(jnp.isfinite(decision.reward))
        bad = jnp.where((carry.bad_reward < 0) & ~finite, carry.t + 1, carry.bad_reward)
        stepped = carry._replace(
            world=world_state, agent=agent_state, t=carry.t + 1, bad_reward=bad
        )
        # steps past the run's end leave the carry as it is, so every chunk of a run can
        # have one shape (one compilation), and runs of any length share the program
        active = carry.t < carry.end
        return jax.tree.map(lambda new, old: jnp.where(active, new, old), stepped, carry), record

    def advance(
        carry: Carry, params: AgentParams, n_steps: int, which: jnp.ndarray | int = default
    ) -> tuple[Carry, StepRecord]:
        """`n_steps` more steps of one seed."""
        # All the chunk's step keys at once: one generator call instead of one a step.
        keys = chunk_keys(carry.key, carry.t, n_steps)
        return jax.lax.scan(lambda c, key_t: step(c, key_t, params, which), carry, keys)

    def run(key: jax.Array, params: AgentParams) -> tuple[jnp.ndarray, StepRecord]:
        """The whole experiment for one seed: (step-0 metrics [2], records [steps]).

        Vmapped, a seed's result does not depend on the batch. Called without vmap, XLA
        may reorder the metrics' final sums: the trajectory is the same, the metrics may
        differ in the last bit.
        """
        carry = init(key, params)
        initial = jnp.stack(evaluate(carry.agent, carry.true_model))
        return initial, advance(carry, params, config.steps)[1]

    return Run(init, step, advance, run, agent_tables, methods)


def chunk_keys(key_steps: jax.Array, t: jnp.ndarray, n_steps: int) -> jax.Array:
    """The keys of steps t..t+n_steps-1, [n_steps]."""
    times = t + jnp.arange(n_steps, dtype=jnp.int32)
    return jax.vmap(step_key, in_axes=(None, 0))(key_steps, times)


class BatchResult(NamedTuple):
    """Host arrays for one method: seeds x steps, or one chunk's piece of them
    (`stream_batch`)."""

    initial: np.ndarray  # [seeds, 2], (distance, margin_error) at step 0
    records: StepRecord  # each field [seeds, steps], steps start+1..start+steps
    # the traced seeds' tables, each field [traced seeds, steps (+ 1 from step 0 where
    # start is 0), ...]
    tables: Tables | None = None
    traced: tuple[int, ...] = ()  # the traced seeds, in the order of `tables`
    start: int = 0  # the steps before the records: 0 for a whole run and for its first piece

    @property
    def first_step(self) -> int:
        """The step of the first row of `tables`, and of the piece's curves: a run's (and
        its first piece's) start from step 0, a later piece's from start + 1."""
        return self.start + 1 if self.start else 0


def bucket_size(n_local: int) -> int:
    """The seeds a device's program is compiled for when it runs `n_local`: the next power
    of two from MIN_BUCKET up to SEED_GROUP, then the next multiple of SEED_GROUP.

    Batches of nearby sizes (a seed alone, 8 seeds, 24 seeds) so share one program. The
    padding costs a batch of fewer than MIN_BUCKET seeds up to MIN_BUCKET seeds' work (a
    seed alone runs 32: milliseconds a step), up to SEED_GROUP at most 2x, and beyond it less
    than one group.
    """
    if n_local > SEED_GROUP:
        return -(-n_local // SEED_GROUP) * SEED_GROUP
    size = MIN_BUCKET
    while size < n_local:
        size *= 2
    return min(size, SEED_GROUP)


def pad_seeds(
    ids: np.ndarray, params: AgentParams, n_devices: int
) -> tuple[np.ndarray, AgentParams]:
    """Pads a batch of seeds to `bucket_size` seeds per shard with extra seeds, to drop at
    the end (a seed's result does not depend on its batch, padding included).

    Args:
      ids: the seed indices [seeds].
      params: each field a scalar or one value per seed.
      n_devices: the shard count.

    Returns:
      The ids followed by new ones past the largest, and params with one value per padded
      seed (the padding repeats the last seed's).
    """
    n_pad = bucket_size(-(-len(ids) // n_devices)) * n_devices - len(ids)
    padded = np.concatenate([ids, ids.max() + 1 + np.arange(n_pad)])
    params = jax.tree.map(
        lambda p: jnp.pad(jnp.broadcast_to(p, ids.shape), (0, n_pad), mode="edge"), params
    )
    return padded, params


def run_batch(
    config: ExperimentConfig,
    method: str,
    progress: bool = True,
    params: AgentParams | None = None,
    seed_ids: Sequence[int] | None = None,
    trace: bool | Sequence[int] = (),
) -> BatchResult:
    """Runs seeds of `method` vmapped, in jitted chunks of about `config.chunk` steps (one
    compilation), with a progress bar: `stream_batch`'s pieces joined into one result, held
    in memory (seeds x steps); `stream_batch` hands them over one chunk at a time instead.

    Raises:
      numerics.NumericsError: at the first chunk with a non-finite metric or reward table, or
        a count past what the dtype holds exactly (`check_chunk`), before anything is
        returned.
      ValueError: a traced seed that is not in the batch.
    """
    pieces: list[BatchResult] = []
    stream_batch(config, method, pieces.append, progress, params, seed_ids, trace)
    return join_pieces(pieces)


def stream_batch(
    config: ExperimentConfig,
    method: str,
    consume: Callable[[BatchResult], Any],
    progress: bool = True,
    params: AgentParams | None = None,
    seed_ids: Sequence[int] | None = None,
    trace: bool | Sequence[int] = (),
) -> None:
    """Runs seeds of `method` as `run_batch` does, handing each chunk's piece of the result
    to `consume` once it is checked, and keeping none: memory holds one chunk, whatever the
    run's steps.

    Args:
      config: the experiment.
      method: one of config.methods.
      consume: called once a chunk, in step order, with that chunk's BatchResult (`start`:
        the steps before it; the first piece also holds step 0's tables).
      progress: show a progress bar.
      params: numeric hyperparameters, default from config.agent; each field a scalar or
        one value per seed in `seed_ids` (a vectorized sweep runs grid points as seeds).
      seed_ids: which seeds to run (default 0..config.seeds-1). A seed's results are the
        same bit for bit whatever batch it is in, including a batch of one.
      trace: the seeds (of `seed_ids`) whose learning-progress, prediction and reward
        tables are recorded at every step, by the same program that runs the batch (about
        100 numbers per traced seed-step); True: every seed.

    Raises:
      numerics.NumericsError: at the first chunk with a non-finite metric or reward table, or
        a count past what the dtype holds exactly (`check_chunk`), before that chunk is
        handed over.
      ValueError: a traced seed that is not in the batch.
    """
    with jax.enable_x64(config.dtype == "float64"):
        params = agent_params(config.agent, config.dtype) if params is None else params
        ids = np.arange(config.seeds) if seed_ids is None else np.asarray(seed_ids)
        traced = tuple(int(i) for i in ids) if trace is True else tuple(trace or ())
        position = {int(seed): k for k, seed in enumerate(ids)}
        if missing := [seed for seed in traced if seed not in position]:
            raise ValueError(f"traced seeds {missing} are not in the batch {ids.tolist()}")
        n_chunks = -(-config.steps // config.chunk)
        chunk = -(-config.steps // n_chunks)  # equal chunks; the last may overrun, masked
        n_devices = len(seed_devices())
        padded, params = pad_seeds(ids, params, n_devices)
        rows = [position[seed] for seed in traced]
        slots, where = trace_slots(rows, len(padded) // n_devices, n_devices)
        init, advance, which = programs(config, method, chunk, slots.shape[1] if traced else 0)
        carry, initial, first = init(seed_keys(config.seed, padded), params, config.steps, which)
        # compiled (or loaded) here, before the progress bar starts, so that its estimate
        # counts steps only, and the log says which of the two it was
        advance = compiled(
            advance, (carry, params, slots, which), family(config, method), len(padded), chunk
        )
        alpha = np.asarray(params.alpha)[: len(ids)]
        initial = np.asarray(initial)[: len(ids)]
        named = {name: initial[:, i : i + 1] for i, name in enumerate(CURVE_METRICS)}
        numerics.check_finite(method, named, alpha, config.dtype, ids, first_step=0)
        with tqdm(
            total=config.steps, desc=method, unit="step", disable=not progress, leave=False
        ) as bar:
            for i in range(n_chunks):
                carry, out = advance(carry, params, slots, which)
                out = jax.device_get(out)
                n_steps = min(chunk, config.steps - i * chunk)
                records = out[0] if traced else out
                check_chunk(method, config.dtype, carry, records, ids, alpha, i * chunk, n_steps)
                records = jax.tree.map(itemgetter((slice(len(ids)), slice(n_steps))), records)
                step_tables = None
                if traced:
                    # each group's slots: [groups, chunk, slots, ...] -> the traced seeds'
                    # [n_steps, ...], after the step-0 tables in the first piece
                    traced_rows = itemgetter((where[:, 0], slice(n_steps), where[:, 1]))
                    step_tables = jax.tree.map(traced_rows, out[1])
                    if i == 0:
                        step_tables = jax.tree.map(
                            lambda start, rest: np.concatenate(
                                [np.asarray(start)[rows, None], rest], axis=1
                            ),
                            first,
                            step_tables,
                        )
                consume(BatchResult(initial, records, step_tables, traced, start=i * chunk))
                bar.update(n_steps)


def join_pieces(pieces: Sequence[BatchResult]) -> BatchResult:
    """`stream_batch`'s pieces of one run, in step order, as one BatchResult of the run."""
    join = partial(jax.tree.map, lambda *parts: np.concatenate(parts, axis=1))
    head = pieces[0]
    tables = join(*[p.tables for p in pieces]) if head.traced else None
    return BatchResult(head.initial, join(*[p.records for p in pieces]), tables, head.traced)


_COMPILED: OrderedDict[tuple, Callable] = OrderedDict()  # (program, shapes) -> executable


class _CacheHits:
    """Counts JAX's persistent compile-cache hits in this process (a monitoring listener,
    registered on first use by `compiled`)."""

    count = 0
    listening = False

    @classmethod
    def listen(cls) -> None:
        if not cls.listening:
            jax.monitoring.register_event_listener(cls.record)
            cls.listening = True

    @classmethod
    def record(cls, event: str, **kwargs: Any) -> None:
        if event == "/jax/compilation_cache/cache_hits":
            cls.count += 1


def compiled(
    program: Callable, args: tuple, methods: Sequence[str], n_seeds: int, chunk: int
) -> Callable:
    """The executable of the jitted `program` for `args`' shapes: built once per process,
    logging first what is being compiled, then whether XLA compiled it or it was loaded from
    the persistent compile cache (`jaxcur.engine.compile_cache`), and how long that took.

    Args:
      program: a jitted function (`programs`'s advance).
      args: the arguments it will be called with (their shapes, dtypes and shardings).
      methods, n_seeds, chunk: for the message (the methods the program runs, the padded
        seeds, the steps a call).
    """
    shapes = jax.tree.map(lambda x: (x.shape, str(x.dtype), str(getattr(x, "sharding", ""))), args)
    key = (program, jax.tree.structure(args), tuple(jax.tree.leaves(shapes)))
    label = ", ".join(methods)
    if key in _COMPILED:
        _COMPILED.move_to_end(key)
        log.debug("%s: the step is compiled already", label)
        return _COMPILED[key]
    _CacheHits.listen()
    n_devices = len(seed_devices())
    what = "the step" if len(methods) == 1 else f"one step for its {len(methods)} methods"
    log.info(
        "%s: compiling %s for %d seeds (%d a device) x %d steps a chunk",
        label,
        what,
        n_seeds,
        n_seeds // n_devices,
        chunk,
    )
    hits, start = _CacheHits.count, time.perf_counter()
    executable = cast("jax.stages.Wrapped", program).lower(*args).compile()
    took = time.perf_counter() - start
    if _CacheHits.count > hits:
        log.info("%s: step loaded from the compile cache in %.1f s", label, took)
    else:
        log.info("%s: step compiled in %.1f s (cached for later runs)", label, took)
    _COMPILED[key] = executable
    while len(_COMPILED) > MAX_PROGRAMS:
        _COMPILED.popitem(last=False)
    return executable


def family(config: ExperimentConfig, method: str) -> tuple[str, ...]:
    """The methods whose runs share `method`'s program: the job's methods (`config.methods`,
    in order), or `method` alone if it is not one of them."""
    methods = tuple(dict.fromkeys(config.methods))
    return methods if method in methods else (method,)


def programs(
    config: ExperimentConfig, method: str, chunk: int, n_slots: int = 0
) -> tuple[Callable, Callable, jnp.ndarray]:
    """`batched(make_run(config, method, family(config, method)), chunk, n_slots)`, built
    once per process for each program, and `which`, the method's index in it: every method
    of a job runs one program (`agent.make_agent` of several methods), so a job compiles
    once, not once a method. A later batch of the same program (any of its methods, seeds,
    base seed, traced seeds or numeric hyperparameters, run length) reuses the jitted
    functions, and with them every shape they compiled.

    The key is everything the program is built from: the world, the agent's static fields
    (its numeric ones, alpha, gamma and transition_lr, reach the program as `AgentParams` at
    call time, as in the vectorized sweep), the dtype, the family's registered signals, the
    chunk, the traced slots per group and the devices. The run's steps are data (the
    carry's `end`), not part of the program.
    """
    static = dataclasses.replace(config.agent, **NUMERIC_DEFAULTS)
    methods = family(config, method)
    key = (
        config.world,
        static,
        config.dtype,
        tuple(signals.get(name) for name in methods),
        chunk,
        n_slots,
        tuple(seed_devices()),
    )
    if key in _PROGRAMS:
        _PROGRAMS.move_to_end(key)
    else:
        built = make_run(dataclasses.replace(config, agent=static, steps=chunk), method, methods)
        _PROGRAMS[key] = batched(built, chunk, n_slots)
        while len(_PROGRAMS) > MAX_PROGRAMS:
            _PROGRAMS.popitem(last=False)  # the least recently used, with its executables
    init, advance = _PROGRAMS[key]
    return init, advance, jnp.asarray(methods.index(method), jnp.int32)


def group_size(n_local: int) -> int:
    """The seeds a device advances together: the largest divisor of its `n_local` seeds
    that is at most SEED_GROUP."""
    return max(d for d in range(1, min(n_local, SEED_GROUP) + 1) if n_local % d == 0)


def trace_slots(rows: Sequence[int], n_local: int, n_devices: int) -> tuple[np.ndarray, np.ndarray]:
    """Where the traced rows of a padded batch go: each of `n_devices` devices holds
    `n_local` consecutive rows, in groups of `group_size(n_local)` consecutive rows.

    Returns:
      slots [groups, width] int32, each group's traced rows within the group (unused slots
      0: their tables are computed and dropped), and where [rows, 2], the (group, slot) of
      each traced row, in the order of `rows`.
    """
    group = group_size(n_local)
    per_group: list[list[int]] = [[] for _ in range(n_devices * (n_local // group))]
    where = []
    for row in rows:
        where.append((row // group, len(per_group[row // group])))
        per_group[row // group].append(row % group)
    width = max([len(g) for g in per_group] + [1])
    slots = np.array([g + [0] * (width - len(g)) for g in per_group], np.int32)
    return slots, np.array(where, np.int64).reshape(-1, 2)


def check_chunk(
    method: str,
    dtype: str,
    carry: Carry,
    records: StepRecord,
    seed_ids: np.ndarray,
    alpha: np.ndarray,
    steps_before: int,
    n_steps: int,
) -> None:
    """The numerics checks at a chunk's end, on the host (`jaxcur.engine.numerics`): every reward
    table planned on was finite, the chunk's metrics are finite and every RLS inverse is
    still the inverse of A rebuilt from the counts.

    Args:
      carry: the batch's carry after the chunk (seeds past len(seed_ids) are padding).
      records: the chunk's records, host or device arrays [seeds, chunk].
      seed_ids: the batch's seeds, for the messages.
      alpha: one per seed in seed_ids.
      steps_before: steps done before the chunk.
      n_steps: the chunk's steps that count (the rest are past the run's end).

    Raises:
      numerics.NumericsError.
    """
    n = len(seed_ids)
    numerics.check_reward(method, np.asarray(carry.bad_reward)[:n], seed_ids)
    named = {name: np.asarray(getattr(records, name)[:n, :n_steps]) for name in CURVE_METRICS}
    numerics.check_finite(method, named, alpha, dtype, seed_ids, first_step=steps_before + 1)
    counts = np.asarray(carry.agent.predictors.counts)[:n]
    numerics.check_counts(method, counts, dtype, steps_before + n_steps, seed_ids)


def batched(experiment: Run, chunk: int, n_slots: int = 0) -> tuple[Callable, Callable]:
    """jit(vmap(...)) of `init` and of `advance` by `chunk` steps, over seeds with one
    AgentParams each, split into one shard per device (`jaxcur.engine.devices`).

    `init(keys, params, end, which)` -> (carry of runs of `end` steps, step-0 metrics
    [seeds, 2], step-0 tables of every seed or None). `advance(carry, params, slots, which)`
    -> (carry,
    records [seeds, chunk]), or with `n_slots` traced seeds per group (carry, (records,
    tables [groups, chunk, n_slots, ...])) where `slots` [groups, n_slots] (`trace_slots`)
    says which rows of each group are traced, and `which` (int32 []) is the method, its
    index in `experiment.methods`: one program for all of them.
    The traced tables come from the batch's own steps, so tracing adds no second program.
    """

    def init(
        keys: jax.Array, params: AgentParams, end: jnp.ndarray, which: jnp.ndarray
    ) -> tuple[Carry, Any, Any]:
        carry = jax.vmap(experiment.init, in_axes=(0, 0, None))(keys, params, end)
        initial = jax.vmap(lambda c: jnp.stack(evaluate(c.agent, c.true_model)))(carry)
        tabulate = jax.vmap(partial(experiment.tables, which=which))
        return carry, initial, tabulate(carry.agent) if n_slots else None

    def run_group(
        carry: Carry, params: AgentParams, slots: jnp.ndarray, which: jnp.ndarray
    ) -> tuple[Carry, Any]:
        """`chunk` steps of one group of seeds: a scan over steps of the vmapped step."""
        keys = jax.vmap(chunk_keys, in_axes=(0, 0, None))(carry.key, carry.t, chunk)
        step = jax.vmap(partial(experiment.step, which=which))
        tabulate = jax.vmap(partial(experiment.tables, which=which))

        def body(carry: Carry, keys_t: jax.Array) -> tuple[Carry, Any]:
            carry, record = step(carry, keys_t, params)
            if not n_slots:
                return carry, record
            agents = jax.tree.map(lambda x: x[slots], carry.agent)
            return carry, (record, tabulate(agents))

        carry, out = jax.lax.scan(body, carry, jnp.swapaxes(keys, 0, 1))
        records = out[0] if n_slots else out
        records = jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), records)  # [group, chunk]
        return carry, (records, out[1]) if n_slots else records

    def advance(
        carry: Carry, params: AgentParams, slots: jnp.ndarray, which: jnp.ndarray
    ) -> tuple[Carry, Any]:
        # Run the device's seeds as consecutive groups of at most SEED_GROUP: a vmapped
        # policy iteration loops until its slowest seed converges, and a small group's
        # working set stays in cache.
        n_seeds = carry.t.shape[0]
        group = group_size(n_seeds)
        grouped = jax.tree.map(
            lambda x: x.reshape((n_seeds // group, group, *x.shape[1:])), (carry, params)
        )
        group_carry, group_params = grouped
        carry, out = jax.lax.map(
            lambda c_p_s: run_group(c_p_s[0], c_p_s[1], c_p_s[2], which),
            (group_carry, group_params, slots),
        )
        records = out[0] if n_slots else out
        flat = jax.tree.map(lambda x: x.reshape((n_seeds, *x.shape[2:])), (carry, records))
        return (flat[0], (flat[1], out[1])) if n_slots else flat

    devices = seed_devices()
    if len(devices) == 1:
        return jax.jit(init), jax.jit(advance)
    mesh = Mesh(np.array(devices), ("seeds",))
    spread = partial(jax.shard_map, mesh=mesh, check_vma=False)
    seeds = P("seeds")
    return (
        jax.jit(spread(init, in_specs=(seeds, seeds, P(), P()), out_specs=seeds)),
        jax.jit(spread(advance, in_specs=(seeds, seeds, seeds, P()), out_specs=seeds)),
    )
