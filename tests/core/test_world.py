"""The block-world of SPEC §1: configurations, available states, every rule of `step`, and
`step` side by side with the NumPy reference."""

import copy
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcur.core import world
from jaxcur.core.checks import ConfigError
from jaxcur.core.params import WorldConfig
from jaxcur.reference import replay

N_ACTIONS = 6


def from_stacks(stacks: list[list[int]], n: int) -> world.WorldState:
    """A WorldState from stacks given as lists of block indices, bottom first."""
    assert sorted(j for stack in stacks for j in stack) == list(range(n))
    stack_of = np.zeros(n, np.int32)
    height = np.zeros(n, np.int32)
    for blocks in stacks:
        for level, j in enumerate(blocks):
            stack_of[j] = blocks[0]
            height[j] = level + 1
    return world.WorldState(stack=jnp.asarray(stack_of), height=jnp.asarray(height))


def to_stacks(state: world.WorldState) -> set[tuple[int, ...]]:
    """The stacks of a WorldState as a set of tuples, bottom first; checks the invariants."""
    stack_of = np.asarray(state.stack)
    height = np.asarray(state.height)
    stacks = set()
    for name in np.unique(stack_of):
        members = np.flatnonzero(stack_of == name)
        ordered = members[np.argsort(height[members])]
        # Heights are 1..H without gaps and the stack is named by its bottom block.
        np.testing.assert_array_equal(np.sort(height[members]), np.arange(1, len(members) + 1))
        assert ordered[0] == name
        stacks.add(tuple(int(j) for j in ordered))
    return stacks


def _draw(candidates: list[int], wanted: list[int]) -> float:
    """The uniform that makes `sampling.choose` take the first of `wanted` among the
    candidates (in index order), or the first candidate when none is wanted."""
    chosen = next((j for j in wanted if j in candidates), None)
    if chosen is None or not candidates:
        return 0.0
    return (candidates.index(chosen) + 0.5) / len(candidates)


def noise(
    n: int,
    state: world.WorldState,
    s: int,
    target: int | list[int] | None = None,
    pick: list[int] | tuple[int, ...] = (),
    flip: float = 0.5,
    fall: int | None = None,
) -> world.WorldNoise:
    """Hand-made draws for placing at height `s` in `state` (stream 2: one uniform per
    choice): the target stack is that of the first block of `target` that tops a stack of
    height s, the placed block the first of `pick` that is free, `fall` is k - 1."""
    stack, height = np.asarray(state.stack), np.asarray(state.height)
    stack_height = np.array([height[stack == stack[j]].max() for j in range(n)])
    top = height == stack_height
    targets = [j for j in range(n) if top[j] and stack_height[j] == s and s > 0]
    wanted = [target] if isinstance(target, int) else list(target or [])
    u_target = _draw(targets, wanted)
    chosen = targets[min(int(u_target * len(targets)), len(targets) - 1)] if targets else None
    target_stack = stack[chosen] if chosen is not None else -1
    free = [j for j in range(n) if top[j] and stack[j] != target_stack]
    u_fall = 0.0 if fall is None else (fall + 0.5) / max(s, 1)
    return world.WorldNoise(
        target=jnp.asarray(u_target, jnp.float32),
        pick=jnp.asarray(_draw(free, list(pick)), jnp.float32),
        flip=jnp.asarray(flip, jnp.float32),
        fall=jnp.asarray(u_fall, jnp.float32),
    )


def model_with_margin(n: int, s: int, a: int, margin: float) -> jnp.ndarray:
    """A true model with u[s, a] + u[s, 6] = margin, zero elsewhere."""
    u = np.zeros((n, N_ACTIONS + 1), np.float32)
    u[s, a] = margin / 2
    u[s, N_ACTIONS] = margin / 2
    return jnp.asarray(u)


def random_stacks(rng: np.random.Generator, n: int) -> list[list[int]]:
    """A uniformly random order of the blocks cut at random places into stacks."""
    order = [int(j) for j in rng.permutation(n)]
    cuts = sorted(rng.choice(np.arange(1, n), rng.integers(0, n), replace=False).tolist())
    return [order[i:j] for i, j in zip([0, *cuts], [*cuts, n], strict=True)]


def test_paper_example_q_and_available_states(maybe_jit):
    state = from_stacks([[0, 1, 2, 3], [4, 6, 7, 5]], 8)
    np.testing.assert_array_equal(
        maybe_jit(world.signed_heights)(state), [-1, -2, -3, 4, -1, 4, -2, -3]
    )
    expected = np.zeros(9, bool)
    expected[[0, 4]] = True
    np.testing.assert_array_equal(maybe_jit(world.available_states)(state), expected)


@pytest.mark.parametrize("n", [2, 8])
def test_init_all_on_floor(maybe_jit, n):
    state = world.init(n)
    assert to_stacks(state) == {(j,) for j in range(n)}
    np.testing.assert_array_equal(world.signed_heights(state), np.ones(n))
    expected = np.zeros(n + 1, bool)
    expected[[0, 1]] = True
    np.testing.assert_array_equal(maybe_jit(world.available_states)(state), expected)
    transitions = maybe_jit(world.available_transitions)(state)
    np.testing.assert_array_equal(transitions, np.repeat(expected[:, None], N_ACTIONS, axis=1))


@pytest.mark.parametrize("n", [2, 8])
def test_one_stack_of_all_blocks_leaves_only_the_floor(maybe_jit, n):
    state = from_stacks([list(range(n))[::-1]], n)
    expected = np.zeros(n + 1, bool)
    expected[0] = True
    np.testing.assert_array_equal(maybe_jit(world.available_states)(state), expected)
    q = -np.arange(1, n + 1)[::-1]
    q[0] = n  # block 0 is the top
    np.testing.assert_array_equal(world.signed_heights(state), q)


@pytest.mark.parametrize("n", [2, 5, 8])
def test_available_states_on_random_configurations(n):
    rng = np.random.default_rng(n)
    available_states = jax.jit(world.available_states)
    for _ in range(20):
        stacks = random_stacks(rng, n)
        expected = np.zeros(n + 1, bool)
        expected[sorted(replay.BlockWorld(n, stacks).available_states())] = True
        np.testing.assert_array_equal(available_states(from_stacks(stacks, n)), expected)


@pytest.mark.parametrize(("n", "h"), [(4, 3), (6, 2), (6, 4), (5, 5)])
def test_max_height_caps_the_available_states(maybe_jit, n, h):
    rng = np.random.default_rng([n, h])
    available_states = maybe_jit(partial(world.available_states, max_height=h))
    transitions = maybe_jit(partial(world.available_transitions, max_height=h))
    for _ in range(20):
        stacks = random_stacks(rng, n)
        state = from_stacks(stacks, n)
        expected = np.zeros(h + 1, bool)
        expected[sorted(replay.BlockWorld(n, stacks, max_height=h).available_states())] = True
        mask = np.asarray(available_states(state))
        np.testing.assert_array_equal(mask, expected)
        assert mask[0] and not mask[h:].any()  # never a placement on a tower of height >= H
        np.testing.assert_array_equal(transitions(state), np.repeat(mask[:, None], N_ACTIONS, 1))


def test_max_height_none_is_n_blocks(maybe_jit):
    n, rng = 6, np.random.default_rng(7)
    for _ in range(10):
        state = from_stacks(random_stacks(rng, n), n)
        np.testing.assert_array_equal(
            maybe_jit(world.available_states)(state),
            maybe_jit(partial(world.available_states, max_height=n))(state),
        )


@pytest.mark.parametrize("seed", [0, 1])
def test_rollout_with_max_height_never_exceeds_it(seed):
    n, h, steps = 5, 3, 150
    rng = np.random.default_rng(seed)
    key, key_model = jax.random.split(jax.random.key(seed))
    u = world.sample_true_model(key_model, h)
    assert u.shape == (h, N_ACTIONS + 1)
    step = jax.jit(world.step)
    available_states = jax.jit(partial(world.available_states, max_height=h))
    all_draws = jax.tree.map(
        np.asarray, jax.vmap(world.sample_noise, (0, None))(jax.random.split(key, steps), n)
    )
    state = world.init(n)
    ref = replay.BlockWorld(n, max_height=h)
    tallest = 0
    for t in range(steps):
        available = np.flatnonzero(np.asarray(available_states(state)))
        assert sorted(ref.available_states()) == available.tolist()
        s = int(rng.choice(available))
        assert s < h
        a = int(rng.integers(N_ACTIONS))
        draws = jax.tree.map(lambda leaf, t=t: leaf[t], all_draws)
        state, outcome = step(draws, state, s, a, u)
        stable, s_next = _replay(ref, draws, s, a, u)
        stacks = to_stacks(state)
        assert stacks == {tuple(stack) for stack in ref.stacks}
        assert (bool(outcome.stable), int(outcome.next_state)) == (stable, s_next)
        tallest = max(tallest, max(len(stack) for stack in stacks))
        assert tallest <= h and s_next <= h
    assert tallest == h  # the rollout did reach the cap


@pytest.mark.parametrize("bad", [1, 6, 2.5, True, 0, -3, "3"])
def test_bad_max_height_is_refused_by_name(bad):
    with pytest.raises(ConfigError) as error:
        WorldConfig(n_blocks=5, max_height=bad)
    message = str(error.value)
    assert f"world.max_height={bad!r}" in message and "[2, 5]" in message


@pytest.mark.parametrize("good", [None, 2, 4, 5])
def test_good_max_height_passes(good):
    config = WorldConfig(n_blocks=5, max_height=good)
    assert config.heights == (5 if good is None else good)


@pytest.mark.parametrize("margin", [2.0, -2.0])
@pytest.mark.parametrize(
    ("pick", "expected"),
    [
        # The top of a tall stack goes to the floor; the block below becomes the top.
        ([2], {(0, 1), (2,), (3,), (4,)}),
        # A block already alone on the floor stays alone.
        ([3], {(0, 1, 2), (3,), (4,)}),
        # Block 0 is not a top (nor is 1), so the next listed top is placed.
        ([0, 1, 4], {(0, 1, 2), (3,), (4,)}),
    ],
)
def test_step_floor_placement(maybe_jit, margin, pick, expected):
    n, a = 5, 3
    state = from_stacks([[0, 1, 2], [3], [4]], n)
    new, outcome = maybe_jit(world.step)(
        noise(n, state, 0, pick=pick), state, 0, a, model_with_margin(n, 0, a, margin)
    )
    assert to_stacks(new) == expected
    assert bool(outcome.stable) == (margin > 0)
    assert int(outcome.next_state) == 1


@pytest.mark.parametrize(
    ("target", "pick", "expected"),
    [
        # Target [2, 3]; block 3 is its own top so it cannot be picked, block 1 is next.
        (3, [3, 1], {(0,), (2, 3, 1), (4,), (5, 6)}),
        # Target [0, 1]; a floor block goes on it, making height 3.
        (1, [4], {(0, 1, 4), (2, 3), (5, 6)}),
        # Picking the top of a height-2 stack leaves its bottom as a floor stack.
        (1, [6], {(0, 1, 6), (2, 3), (4,), (5,)}),
        # Block 4 is asked for first, but its stack has height 1, not s = 2.
        ([4, 3], [1], {(0,), (2, 3, 1), (4,), (5, 6)}),
    ],
)
def test_step_stable_placement(maybe_jit, target, pick, expected):
    n, s, a = 7, 2, 1
    state = from_stacks([[0, 1], [2, 3], [4], [5, 6]], n)
    draws = noise(n, state, s, target=target, pick=pick)
    new, outcome = maybe_jit(world.step)(draws, state, s, a, model_with_margin(n, s, a, 2.0))
    assert to_stacks(new) == expected
    assert bool(outcome.stable)
    assert int(outcome.next_state) == s + 1


@pytest.mark.parametrize(
    ("s", "k"), [(s, k) for s in range(1, 5) for k in range(1, s + 1)], ids=lambda v: str(v)
)
def test_step_falling_keeps_k_blocks(maybe_jit, s, k):
    n, a = 8, 5
    # The target: blocks 0..s-1; the picked block s+1 sits on block s; the rest on the floor.
    target = list(range(s))
    stacks = [target, [s, s + 1], *[[j] for j in range(s + 2, n)]]
    state = from_stacks(stacks, n)
    draws = noise(n, state, s, target=s - 1, pick=[s - 1, s + 1], fall=k - 1)
    new, outcome = maybe_jit(world.step)(draws, state, s, a, model_with_margin(n, s, a, -2.0))
    expected = {tuple(target[:k]), (s,), (s + 1,)}
    expected |= {(j,) for j in target[k:]} | {(j,) for j in range(s + 2, n)}
    assert to_stacks(new) == expected
    assert not bool(outcome.stable)
    assert int(outcome.next_state) == k


@pytest.mark.parametrize(
    "margin", [0.0, 0.2, -0.2, 0.5, -0.5, 0.9, -0.9, 1.0, -1.0, 1.5, -1.5, 3.0, -3.0]
)
def test_outcome_label_flip_threshold(maybe_jit, margin):
    flip_prob = min(max((1.0 - abs(margin)) / 2.0, 0.0), 0.5)
    label = margin >= 0
    label_fn = maybe_jit(world.outcome_label)
    m = jnp.asarray(margin, jnp.float32)
    assert bool(label_fn(m, jnp.asarray(flip_prob + 1e-3, jnp.float32))) == label
    assert bool(label_fn(m, jnp.asarray(0.999, jnp.float32))) == label
    if flip_prob > 0:
        below = jnp.asarray(flip_prob - 1e-3, jnp.float32)
        assert bool(label_fn(m, below)) != label
    # A flip probability of 0 never flips, even with the smallest draw.
    assert bool(label_fn(m, jnp.asarray(0.0, jnp.float32))) == (label != (flip_prob > 0))


@pytest.mark.parametrize(("flip", "stable"), [(0.2, False), (0.3, True)])
def test_step_label_from_margin_and_flip_noise(maybe_jit, flip, stable):
    n, s, a = 4, 1, 2
    state = from_stacks([[0], [1], [2], [3]], n)
    u = model_with_margin(n, s, a, 0.5)  # flip probability 0.25
    draws = noise(n, state, s, target=0, pick=[1], flip=flip, fall=0)
    new, outcome = maybe_jit(world.step)(draws, state, s, a, u)
    assert bool(outcome.stable) == stable
    assert int(outcome.next_state) == (2 if stable else 1)
    expected = {(0, 1), (2,), (3,)} if stable else {(0,), (1,), (2,), (3,)}
    assert to_stacks(new) == expected


def _replay(ref: replay.BlockWorld, draws: world.WorldNoise, s, a, u) -> tuple[bool, int]:
    return ref.execute(
        s,
        a,
        np.asarray(u, np.float64),
        np.asarray(draws.target),
        np.asarray(draws.pick),
        np.asarray(draws.flip),
        np.asarray(draws.fall),
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_step_matches_reference_on_random_configurations(seed):
    rng = np.random.default_rng(seed)
    key = jax.random.key(seed)
    step = jax.jit(world.step)
    n, trials = 6, 60
    key_noise, key_model = jax.random.split(key)
    all_draws = jax.tree.map(
        np.asarray, jax.vmap(world.sample_noise, (0, None))(jax.random.split(key_noise, trials), n)
    )
    models = np.asarray(
        jax.vmap(world.sample_true_model, (0, None))(jax.random.split(key_model, trials), n)
    )
    for trial in range(trials):
        stacks = random_stacks(rng, n)
        state = from_stacks(stacks, n)
        s = int(rng.choice(sorted(replay.BlockWorld(n, stacks).available_states())))
        a = int(rng.integers(N_ACTIONS))
        draws = jax.tree.map(lambda leaf, trial=trial: leaf[trial], all_draws)
        u = models[trial]
        new, outcome = step(draws, state, s, a, u)
        ref = replay.BlockWorld(n, copy.deepcopy(stacks))
        stable, s_next = _replay(ref, draws, s, a, u)
        assert to_stacks(new) == {tuple(stack) for stack in ref.stacks}
        assert bool(outcome.stable) == stable
        assert int(outcome.next_state) == s_next


@pytest.mark.parametrize("seed", [0, 1])
def test_rollout_keeps_invariants_and_matches_reference(seed):
    n, steps = 5, 200
    rng = np.random.default_rng(seed)
    key, key_model = jax.random.split(jax.random.key(seed))
    u = world.sample_true_model(key_model, n)
    step = jax.jit(world.step)
    available_states = jax.jit(world.available_states)
    all_draws = jax.tree.map(
        np.asarray, jax.vmap(world.sample_noise, (0, None))(jax.random.split(key, steps), n)
    )
    state = world.init(n)
    ref = replay.BlockWorld(n)
    visited = set()
    for t in range(steps):
        available = np.flatnonzero(np.asarray(available_states(state)))
        s = int(rng.choice(available))
        a = int(rng.integers(N_ACTIONS))
        draws = jax.tree.map(lambda leaf, t=t: leaf[t], all_draws)
        state, outcome = step(draws, state, s, a, u)
        stable, s_next = _replay(ref, draws, s, a, u)
        stacks = to_stacks(state)  # checks stack = bottom block and gap-free heights
        assert stacks == {tuple(stack) for stack in ref.stacks}
        assert (bool(outcome.stable), int(outcome.next_state)) == (stable, s_next)
        assert max(len(stack) for stack in stacks) >= s_next
        visited.add(s)
    assert len(visited) >= 3  # the rollout did reach heights above the floor


INPUTS = np.concatenate([np.eye(N_ACTIONS), np.ones((N_ACTIONS, 1))], axis=1)  # x_a as rows


def test_features(maybe_jit):
    inputs = INPUTS
    features = maybe_jit(world.features)
    for a in range(N_ACTIONS):
        expected = np.zeros(N_ACTIONS + 1)
        expected[a] = 1.0
        expected[-1] = 1.0
        np.testing.assert_array_equal(features(jnp.asarray(a)), expected)
        np.testing.assert_array_equal(inputs[a], expected)


def test_margins_are_u_dot_x_for_every_action(maybe_jit):
    rng = np.random.default_rng(0)
    u = rng.uniform(-1, 1, (4, N_ACTIONS + 1)).astype(np.float32)
    inputs = INPUTS
    np.testing.assert_allclose(maybe_jit(world.margins)(jnp.asarray(u)), u @ inputs.T, rtol=1e-6)
    true_margin = maybe_jit(world.true_margin)
    for s, a in [(0, 0), (3, 5), (2, 1)]:
        np.testing.assert_allclose(true_margin(jnp.asarray(u), s, a), u[s] @ inputs[a], rtol=1e-6)
