"""RLS against closed-form ridge regression, the confidence and learning progress of Eq. (2)
and Eq. (4), and the reward tables built from them (SPEC §2): the Sherman-Morrison predictor
for any inputs (`rls.rls`), and the closed forms of the agent's action inputs
(`rls.rls_counts`) against it, against LAPACK and against exact rationals."""

from fractions import Fraction

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcur.core import rewards, rls, world
from jaxcur.reference import exact

DIM = 7
INPUTS = np.concatenate([np.eye(6), np.ones((6, 1))], axis=1)


def sample_inputs(rng: np.random.Generator, kind: str, count: int) -> np.ndarray:
    if kind == "actions":
        return INPUTS[rng.integers(0, 6, count)]
    return rng.normal(size=(count, DIM))


def run_updates(update, state: rls.RLSState, xs: np.ndarray, ys: np.ndarray, dtype: str):
    for x, y in zip(xs, ys, strict=True):
        state = update(state, jnp.asarray(x, dtype), jnp.asarray(y, dtype))
    return state


def ridge(alpha: float, xs: np.ndarray, ys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """w = (alpha I + X^T X)^-1 X^T y and the inverse itself, in float64."""
    a_inv = np.linalg.inv(alpha * np.eye(xs.shape[1]) + xs.T @ xs)
    return a_inv @ xs.T @ ys, a_inv


def random_state(seed: int, count: int = 12, dtype: str = "float64") -> rls.RLSState:
    """A predictor after `count` random action inputs with random +-1 labels, in closed form."""
    rng = np.random.default_rng(seed)
    xs = sample_inputs(rng, "actions", count)
    ys = rng.choice([-1.0, 1.0], count)
    _, a_inv = ridge(float(rng.uniform(0.3, 3.0)), xs, ys)
    return rls.RLSState(a_inv=jnp.asarray(a_inv, dtype), b=jnp.asarray(xs.T @ ys, dtype))


@pytest.mark.parametrize("kind", ["actions", "general"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rls_is_ridge_regression_float64(maybe_jit, kind, seed):
    rng = np.random.default_rng(seed)
    alpha = float(rng.uniform(0.1, 5.0))
    xs = sample_inputs(rng, kind, int(rng.integers(1, 40)))
    ys = rng.choice([-1.0, 1.0], len(xs)) if kind == "actions" else rng.normal(size=len(xs))
    w, a_inv = ridge(alpha, xs, ys)
    with jax.enable_x64(True):
        predictor = rls.rls(alpha, DIM, "float64")
        state = run_updates(maybe_jit(predictor.update), predictor.init(), xs, ys, "float64")
        assert state.a_inv.dtype == jnp.float64
        np.testing.assert_allclose(rls.weights(state), w, rtol=1e-9, atol=1e-11)
        np.testing.assert_allclose(state.a_inv, a_inv, rtol=1e-9, atol=1e-11)
        np.testing.assert_allclose(state.b, xs.T @ ys, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("kind", ["actions", "general"])
@pytest.mark.parametrize("seed", [0, 1])
def test_rls_is_ridge_regression_float32(maybe_jit, kind, seed):
    rng = np.random.default_rng(seed)
    xs = sample_inputs(rng, kind, 30)
    ys = rng.choice([-1.0, 1.0], len(xs))
    w, a_inv = ridge(1.0, xs, ys)
    predictor = rls.rls(1.0, DIM)
    state = run_updates(maybe_jit(predictor.update), predictor.init(), xs, ys, "float32")
    assert state.a_inv.dtype == jnp.float32
    np.testing.assert_allclose(rls.weights(state), w, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(state.a_inv, a_inv, rtol=1e-4, atol=1e-5)


def test_init_is_scaled_identity():
    state = rls.rls(2.5, DIM).init()
    np.testing.assert_allclose(state.a_inv, np.eye(DIM) / 2.5, rtol=1e-7)
    np.testing.assert_array_equal(state.b, np.zeros(DIM))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_confidence_and_learning_progress_eq4(maybe_jit, seed):
    rng = np.random.default_rng(seed)
    with jax.enable_x64(True):
        state = random_state(seed)
        predictor = rls.rls(1.0, DIM, "float64")  # update does not depend on alpha
        confidence = maybe_jit(rls.confidence)
        progress = maybe_jit(rls.learning_progress)
        a_inv = np.asarray(state.a_inv)
        for x in [*INPUTS, *rng.normal(size=(3, DIM))]:
            x = jnp.asarray(x)
            v = float(np.asarray(x) @ a_inv @ np.asarray(x))
            np.testing.assert_allclose(confidence(state, x), np.sqrt(v), rtol=1e-12)
            lp = progress(state, x)
            np.testing.assert_allclose(lp, np.sqrt(v) - np.sqrt(v / (1 + v)), rtol=1e-10)
            for y in [-1.0, 1.0, 0.3]:
                after = predictor.update(state, x, jnp.asarray(y))
                np.testing.assert_allclose(
                    lp, confidence(state, x) - confidence(after, x), rtol=1e-9, atol=1e-14
                )
            assert float(lp) > 0


@pytest.mark.parametrize("v", [1e-2, 1e-4, 1e-6, 1e-8, 1e-10])
def test_learning_progress_is_accurate_at_tiny_v_float32(maybe_jit, v):
    # A^-1 = (v / 2) I gives x_a^T A^-1 x_a = v for an action input, without cancellation,
    # so only the formula's own rounding is left; sqrt(v) - sqrt(v / (1 + v)) in float32
    # would lose most digits here.
    x = INPUTS[2]
    state = rls.RLSState(
        a_inv=jnp.asarray(np.eye(DIM) * v / 2, jnp.float32), b=jnp.zeros(DIM, jnp.float32)
    )
    v64 = float(x @ np.asarray(state.a_inv, np.float64) @ x)
    expected = np.sqrt(v64) - np.sqrt(v64 / (1 + v64))  # float64
    got = maybe_jit(rls.learning_progress)(state, jnp.asarray(x, jnp.float32))
    assert got.dtype == jnp.float32
    np.testing.assert_allclose(got, expected, rtol=1e-5)


@pytest.mark.parametrize("seed", [0, 1])
def test_learning_progress_float32_after_many_counts(seed):
    # About 1000 tries per action: A^-1 is ill-conditioned along the bias direction, and
    # float32 still keeps LP within 0.2 %.
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, 6, 6000)
    predictor = rls.rls(1.0, DIM)
    inputs = jnp.asarray(INPUTS, jnp.float32)

    @jax.jit
    def run(actions):
        def body(state, a):
            return predictor.update(state, inputs[a], jnp.float32(1.0)), None

        return jax.lax.scan(body, predictor.init(), actions)[0]

    state = run(jnp.asarray(actions))
    counts = np.bincount(actions, minlength=6)
    a_inv = np.linalg.inv(np.eye(DIM) + INPUTS.T @ (counts[:, None] * INPUTS))
    for x in INPUTS:
        v = x @ a_inv @ x
        expected = np.sqrt(v) - np.sqrt(v / (1 + v))
        np.testing.assert_allclose(
            rls.learning_progress(state, jnp.asarray(x, jnp.float32)), expected, rtol=2e-3
        )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_prob_stable(maybe_jit, seed):
    rng = np.random.default_rng(seed)
    a_inv = np.eye(DIM) * rng.uniform(0.2, 1.0)
    b = rng.normal(scale=3.0, size=DIM)  # margins well outside [-1, 1] too
    state = rls.RLSState(a_inv=jnp.asarray(a_inv, jnp.float32), b=jnp.asarray(b, jnp.float32))
    prob = maybe_jit(rls.prob_stable)
    margins = []
    for x in INPUTS:
        m = (a_inv @ b) @ x
        margins.append(m)
        np.testing.assert_allclose(
            prob(state, jnp.asarray(x, jnp.float32)), np.clip((1 + m) / 2, 0, 1), atol=1e-6
        )
        np.testing.assert_allclose(rls.margin(state, jnp.asarray(x, jnp.float32)), m, atol=1e-5)
    assert np.any(np.abs(margins) > 1)


def test_a_inv_stays_spd_after_many_updates_float32():
    rng = np.random.default_rng(0)
    actions = jnp.asarray(rng.integers(0, 6, 10_000))
    labels = jnp.asarray(rng.choice([-1.0, 1.0], 10_000), jnp.float32)
    predictor = rls.rls(1.0, DIM)
    inputs = jnp.asarray(INPUTS, jnp.float32)

    @jax.jit
    def run(actions, labels):
        def body(state, step):
            a, y = step
            return predictor.update(state, inputs[a], y), None

        return jax.lax.scan(body, predictor.init(), (actions, labels))[0]

    a_inv = np.asarray(run(actions, labels).a_inv, np.float64)
    np.testing.assert_array_equal(a_inv, a_inv.T)
    assert np.linalg.eigvalsh(a_inv).min() > 0
    counts = np.bincount(np.asarray(actions), minlength=6)
    exact = np.linalg.inv(np.eye(DIM) + INPUTS.T @ (counts[:, None] * INPUTS))
    np.testing.assert_allclose(a_inv, exact, atol=1e-4)


def counts_state(
    counts: np.ndarray, labels: np.ndarray, alpha: float, dtype: str = "float32"
) -> rls.RLSCounts:
    """An `RLSCounts` (stackable) from counts n [..., 6] and label sums [..., 6]."""
    b = np.concatenate([labels, labels.sum(axis=-1, keepdims=True)], axis=-1)
    return rls.RLSCounts(
        counts=jnp.asarray(counts, dtype),
        b=jnp.asarray(b, dtype),
        alpha=jnp.full(np.shape(counts)[:-1], alpha, dtype),
    )


def predictors_for(seed: int, n: int) -> rls.RLSCounts:
    """n float32 predictors after a few random tries each (height s: s tries), stacked."""
    rng = np.random.default_rng(seed)
    counts = np.zeros((n, 6), int)
    for s in range(n):
        np.add.at(counts[s], rng.integers(0, 6, s), 1)
    labels = counts * rng.choice([-1, 1], (n, 6))
    return counts_state(counts, labels, float(rng.uniform(0.3, 3.0)))


def random_counts(seed: int, heights: int = 9) -> tuple[np.ndarray, np.ndarray]:
    """Counts [heights, 6] (height 0 untried, some actions of height 1 untried) and label
    sums that each lie between -n and n."""
    rng = np.random.default_rng(seed)
    counts = rng.integers(0, 60, (heights, 6))
    counts[0] = 0
    counts[1, :3] = 0
    labels = rng.integers(-counts, counts + 1)
    return counts, labels


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_counts_predictor_is_the_sherman_morrison_predictor(seed: int) -> None:
    """The same samples into both predictors, float64: the same weights, variances, A^-1 x_a
    and A^-1."""
    rng = np.random.default_rng(seed)
    alpha = float(rng.uniform(0.1, 5.0))
    with jax.enable_x64(True):
        general, counted = rls.rls(alpha, DIM, "float64"), rls.rls_counts(alpha, "float64")
        a_state, c_state = general.init(), counted.init()
        for a, y in zip(rng.integers(0, 6, 150), rng.choice([-1.0, 1.0], 150), strict=True):
            x = world.features(jnp.asarray(a), "float64")
            a_state = general.update(a_state, x, jnp.asarray(y))
            c_state = counted.update(c_state, x, jnp.asarray(y))
        np.testing.assert_allclose(rls.weights(c_state), rls.weights(a_state), rtol=1e-10)
        np.testing.assert_allclose(c_state.a_inv, a_state.a_inv, rtol=1e-10, atol=1e-13)
        np.testing.assert_allclose(c_state.b, a_state.b, rtol=0)
        v = [rls.variance(a_state, jnp.asarray(x)) for x in INPUTS]
        np.testing.assert_allclose(rls.variances(c_state), v, rtol=1e-10)
        gains = [np.asarray(a_state.a_inv) @ x for x in INPUTS]
        np.testing.assert_allclose(rls.gains(c_state), gains, rtol=1e-10, atol=1e-13)
        for x in INPUTS:
            x = jnp.asarray(x)
            np.testing.assert_allclose(
                rls.learning_progress(c_state, x), rls.learning_progress(a_state, x), rtol=1e-10
            )


@pytest.mark.parametrize("alpha", [1.0, 0.01, 7.3, 1e-3])
def test_closed_forms_are_lapacks_inverse(alpha: float) -> None:
    counts, labels = random_counts(int(alpha * 100) + 5)
    with jax.enable_x64(True):
        state = counts_state(counts, labels, alpha, "float64")
        a_inv = np.linalg.inv(_explicit(counts, alpha))  # [9, 7, 7]
        np.testing.assert_allclose(rls.inverse(state), a_inv, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(state.a_inv, a_inv, rtol=1e-9, atol=1e-12)
        gains = np.einsum("hij,aj->hai", a_inv, INPUTS)
        np.testing.assert_allclose(rls.gains(state), gains, rtol=1e-9, atol=1e-12)
        v = np.einsum("ai,hai->ha", INPUTS, gains)
        np.testing.assert_allclose(rls.variances(state), v, rtol=1e-9)


@pytest.mark.parametrize("alpha", [1e-12, 1e-6, 1e-3])
def test_closed_forms_keep_float32_precision_at_a_tiny_alpha(alpha: float) -> None:
    """In float32 at a tiny alpha every closed form is within a few ulps of the exact
    rational value, where v read off the float32 A^-1 (entries of order 1/alpha) cancels."""
    counts, labels = random_counts(11, heights=4)
    state = counts_state(counts, labels, alpha, "float32")
    v, gains = np.asarray(rls.variances(state)), np.asarray(rls.gains(state))
    w = np.asarray(rls.weights(state))
    lost = []
    a_inv32 = np.asarray(state.a_inv)
    for h in range(len(counts)):
        exact_inverse = exact.inverse(counts[h], Fraction(alpha))
        exact_w = exact.solve(counts[h], np.append(labels[h], labels[h].sum()), Fraction(alpha))
        np.testing.assert_allclose(w[h], [float(x) for x in exact_w], rtol=1e-5, atol=1e-6)
        for a in range(6):
            column = [exact_inverse[i][a] + exact_inverse[i][6] for i in range(7)]
            exact_v = column[a] + column[6]
            np.testing.assert_allclose(v[h, a], float(exact_v), rtol=1e-6)
            np.testing.assert_allclose(gains[h, a], [float(c) for c in column], rtol=1e-5)
            read_off = float(INPUTS[a] @ a_inv32[h].astype(np.float64) @ INPUTS[a])
            lost.append(abs(read_off - float(exact_v)) / float(exact_v))
    if alpha <= 1e-6:  # the form the closed one replaces: far off in float32
        assert max(lost) > 0.1


@pytest.mark.parametrize("seed", [0, 1])
def test_counts_predictor_float32_after_many_tries(seed: int) -> None:
    """10^5 tries: float32 LP within 1e-5 of the float64 value for every action."""
    rng = np.random.default_rng(seed)
    counts = np.bincount(rng.integers(0, 6, 100_000), minlength=6)
    state32 = counts_state(counts, counts * 0, 1.0, "float32")
    with jax.enable_x64(True):
        state64 = counts_state(counts, counts * 0, 1.0, "float64")
        for x in INPUTS:
            exact = float(rls.learning_progress(state64, jnp.asarray(x)))
            got = rls.learning_progress(state32, jnp.asarray(x, jnp.float32))
            np.testing.assert_allclose(got, exact, rtol=1e-5)


def test_closed_forms_give_each_predictor_its_bits_alone_and_in_a_batch() -> None:
    counts, labels = random_counts(3, heights=64)
    stacked = counts_state(counts, labels, 0.5)
    functions = [rls.variances, rls.gains, rls.weights, rls.inverse]
    together = [np.asarray(jax.jit(f)(stacked)) for f in functions]
    for i in (0, 17, 63):
        # alone = a batch of one, as the engine runs every seed (an unbatched [7, 7] may be
        # vectorized another way along its last axis)
        alone = jax.tree.map(lambda leaf, i=i: leaf[i : i + 1], stacked)
        for f, batch in zip(functions, together, strict=True):
            np.testing.assert_array_equal(batch[i], jax.jit(f)(alone)[0])


def test_counts_predictor_update_adds_the_sample() -> None:
    predictor = rls.rls_counts(2.0)
    state = predictor.init()
    np.testing.assert_array_equal(state.counts, np.zeros(6))
    np.testing.assert_array_equal(state.b, np.zeros(7))
    state = predictor.update(state, world.features(jnp.asarray(4)), jnp.float32(-1.0))
    state = predictor.update(state, world.features(jnp.asarray(4)), jnp.float32(1.0))
    state = predictor.update(state, world.features(jnp.asarray(1)), jnp.float32(-1.0))
    np.testing.assert_array_equal(state.counts, [0, 1, 0, 0, 2, 0])
    np.testing.assert_array_equal(state.b, [0, -1, 0, 0, 0, 0, -1])
    assert float(state.alpha) == 2.0


@pytest.mark.parametrize("seed", [0, 1])
def test_expected_progress_table(maybe_jit, seed):
    n = 4
    predictors = predictors_for(seed, n)
    table = np.asarray(maybe_jit(rewards.expected_progress)(predictors))
    assert table.shape == (n + 1, 6)
    np.testing.assert_array_equal(table[n], np.zeros(6))
    for s in range(n):
        state = jax.tree.map(lambda leaf, s=s: leaf[s], predictors)
        for a in range(6):
            x = jnp.asarray(INPUTS[a], jnp.float32)
            np.testing.assert_allclose(
                table[s, a], rls.learning_progress(state, x), rtol=1e-6, atol=1e-9
            )
    assert np.all(table[:n] > 0)


@pytest.mark.parametrize(("seed", "s", "a"), [(0, 0, 0), (1, 2, 5), (2, 3, 3)])
def test_trying_one_action_lowers_the_others_at_that_height(seed, s, a):
    # Paper Fig. 7: the inputs share the bias bit, so one try shrinks every x^T A^-1 x.
    n = 4
    predictors = predictors_for(seed, n)
    before = np.asarray(rewards.expected_progress(predictors))
    update = rls.rls_counts(1.0).update
    tried = update(
        jax.tree.map(lambda leaf: leaf[s], predictors),
        world.features(jnp.asarray(a)),
        jnp.float32(1.0),
    )
    predictors = jax.tree.map(lambda leaf, new: leaf.at[s].set(new), predictors, tried)
    after = np.asarray(rewards.expected_progress(predictors))
    assert np.all(after[s] < before[s])
    assert after[s, a] < before[s, a] * 0.9
    others = np.arange(n + 1) != s
    np.testing.assert_array_equal(after[others], before[others])


def test_expected_progress_at_init():
    # A^-1 = I / alpha gives v = 2 / alpha for every action input.
    n, alpha = 3, 2.0
    predictor = rls.rls_counts(alpha)
    predictors = jax.tree.map(lambda leaf: jnp.stack([leaf] * n), predictor.init())
    v = 2.0 / alpha
    table = rewards.expected_progress(predictors)
    np.testing.assert_allclose(table[:n], np.sqrt(v) - np.sqrt(v / (1 + v)), rtol=1e-6)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_optimistic(maybe_jit, seed):
    rng = np.random.default_rng(seed)
    n = 5
    counts = rng.integers(0, 3, (n + 1, 6)).astype(np.int32)
    counts[n] = 0  # the absorbing row is never rewarded, even though it was never tried
    table = np.asarray(maybe_jit(rewards.optimistic)(jnp.asarray(counts)))
    assert table.shape == (n + 1, 6)
    np.testing.assert_array_equal(table[:n], (counts[:n] == 0).astype(np.float32))
    np.testing.assert_array_equal(table[n], np.zeros(6))
    assert table[:n].any() and not table[:n].all()


def _explicit(counts: np.ndarray, alpha: float) -> np.ndarray:
    """A = alpha I + sum_a n_a x_a x_a^T, x_a = e_a + e_bias, per height, in float64."""
    x = np.concatenate([np.eye(6), np.ones((6, 1))], axis=1)
    return alpha * np.eye(7) + np.einsum("ha,ai,aj->hij", counts, x, x)


@pytest.mark.parametrize("alpha", [1.0, 0.01, 7.3, 1e-3, 1e-30])
def test_weights_in_closed_form_are_the_explicit_solve(alpha: float) -> None:
    """Against A^-1 b from the explicit matrix, in float64 (exact rationals where alpha is
    so small that A is too ill-conditioned for LAPACK: w stays well-defined)."""
    rng = np.random.default_rng(int(alpha * 100) + 1)
    counts = rng.integers(0, 60, (9, 6))
    counts[0] = 0  # the prior
    counts[1, :3] = 0  # some actions never tried
    labels = rng.integers(-1, 2, (9, 6)) * np.minimum(counts, 1) * rng.integers(0, 5, (9, 6))
    b = np.concatenate([labels, labels.sum(axis=1, keepdims=True)], axis=1).astype(float)
    with jax.enable_x64(True):
        w = np.asarray(rls.weights(counts_state(counts, labels, alpha, "float64")))
    if alpha >= 1e-3:
        solved = np.linalg.solve(_explicit(counts, alpha), b[..., None])[..., 0]
        np.testing.assert_allclose(w, solved, rtol=1e-9, atol=1e-9)
        return
    for h in range(len(counts)):
        b_h = np.append(labels[h], labels[h].sum())
        solved = exact.solve(counts[h], b_h, Fraction(alpha))
        np.testing.assert_allclose(w[h], [float(x) for x in solved], rtol=1e-12, atol=1e-300)


def test_weights_in_closed_form_give_each_height_its_bits_alone_and_in_a_batch() -> None:
    rng = np.random.default_rng(3)
    counts = jnp.asarray(rng.integers(0, 40, (64, 6)), jnp.float32)
    b = jnp.asarray(rng.normal(size=(64, 7)), jnp.float32)
    weights = jax.jit(lambda c, b, alpha: rls.weights(rls.RLSCounts(c, b, alpha)))
    together = np.asarray(weights(counts, b, jnp.full(64, 0.5, jnp.float32)))
    for i in (0, 17, 63):
        np.testing.assert_array_equal(together[i], weights(counts[i], b[i], jnp.float32(0.5)))


def test_weights_in_closed_form_are_those_of_the_sherman_morrison_predictor() -> None:
    """The closed form and the engine's RLS predictor (`rls.rls`) agree on the same data."""
    predictor = rls.rls(1.0, 7, "float64")
    rng = np.random.default_rng(4)
    with jax.enable_x64(True):
        state = predictor.init()
        counts = np.zeros(6, int)
        for a, y in zip(rng.integers(0, 6, 200), rng.choice([-1.0, 1.0], 200), strict=True):
            x = jnp.asarray(np.append(np.eye(6)[a], 1.0))
            state = predictor.update(state, x, jnp.asarray(y))
            counts[a] += 1
        counted = rls.RLSCounts(jnp.asarray(counts, "float64"), state.b, jnp.float64(1.0))
        closed = np.asarray(rls.weights(counted))
    np.testing.assert_allclose(closed, np.asarray(rls.weights(state)), rtol=1e-10, atol=1e-12)
