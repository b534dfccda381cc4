"""Regularized least squares (RLS), the sensory predictor of paper §III-C.

Algorithm 1 is missing from the paper's text; this is the regularized least squares of its
refs [8], [19] (SPEC §2): A = alpha I + sum x x^T, b = sum y x, w = A^-1 b. Two forms:

- `rls`: any inputs, A^-1 kept up to date by the Sherman-Morrison formula (`RLSState`);
- `rls_counts`: the agent's inputs x_a = e_a + e_bias only, kept as what A and b are made
  of, the tries n_a of each action and the label sums (`RLSCounts`). A is then an arrowhead
  matrix and A^-1, w and every v = x_a^T A^-1 x_a have closed forms (SPEC §2 allows any exact
  method) with no term that grows like 1/alpha, so a small alpha costs no precision, and
  nothing accumulates rounding from step to step.

The functions below (`weights`, `variance`, `margin`, ...) take either state. One predictor
per placement height; the agent applies them to a stack of heights.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax.numpy as jnp

from jaxcur.core.constants import N_ACTIONS
from jaxcur.core.ops import dot, ordered_sum, symmetric_matvec


class RLSState(NamedTuple):
    """One predictor."""

    a_inv: jnp.ndarray  # [d, d], A^-1
    b: jnp.ndarray  # [d], sum of y x


class RLSCounts(NamedTuple):
    """One predictor of the action inputs x_a = e_a + e_bias (`world.features`).

    A = alpha I + sum_a n_a x_a x_a^T = [[D, n], [n^T, alpha + sum n]], D = diag(d),
    d_a = alpha + n_a: an arrowhead matrix. With g_a = n_a / d_a its Schur complement is
    sigma = alpha (1 + sum_a g_a), and

        A^-1 = [[D^-1 + g g^T / sigma, -g / sigma], [-g^T / sigma, 1 / sigma]].

    The counts and label sums are integers, exact in float32 up to 2^24.
    """

    counts: jnp.ndarray  # [..., 6] n_a, the tries of each action, in the float dtype
    b: jnp.ndarray  # [..., 7] sum y x: the label sums of each action, their total last
    alpha: jnp.ndarray  # [...] the prior A_0 = alpha I

    @property
    def a_inv(self) -> jnp.ndarray:
        """A^-1 [..., 7, 7] in closed form (`inverse`), for signals that read it whole."""
        return inverse(self)


class Predictor(NamedTuple):
    """An RLS predictor with its regularizer fixed, in the style of optax transforms."""

    init: Callable[[], RLSState]
    update: Callable[[RLSState, jnp.ndarray, jnp.ndarray], RLSState]


class CountsPredictor(NamedTuple):
    """`Predictor` for `RLSCounts`."""

    init: Callable[[], RLSCounts]
    update: Callable[[RLSCounts, jnp.ndarray, jnp.ndarray], RLSCounts]


def rls(alpha: jnp.ndarray | float, dim: int, dtype: str = "float32") -> Predictor:
    """Builds an RLS predictor with A_0 = alpha I_dim.

    `alpha` may be a traced value, so a sweep can vmap over it.
    """

    def init() -> RLSState:
        eye = jnp.eye(dim, dtype=dtype)
        return RLSState(a_inv=eye / jnp.asarray(alpha, dtype), b=jnp.zeros(dim, dtype))

    def update(state: RLSState, x: jnp.ndarray, y: jnp.ndarray) -> RLSState:
        """Adds the sample (x, y): A^-1 <- A^-1 - (A^-1 x)(A^-1 x)^T / (1 + x^T A^-1 x)."""
        a_inv_x = symmetric_matvec(state.a_inv, x)
        v = dot(x, a_inv_x)
        # u_i u_j = u_j u_i exactly, so a symmetric A^-1 stays symmetric bit for bit.
        a_inv = state.a_inv - jnp.outer(a_inv_x, a_inv_x) / (1.0 + v)
        return RLSState(a_inv=a_inv, b=state.b + y * x)

    return Predictor(init=init, update=update)


def rls_counts(alpha: jnp.ndarray | float, dtype: str = "float32") -> CountsPredictor:
    """Builds the closed-form RLS predictor of the action inputs x_a = e_a + e_bias
    (`RLSCounts`), with A_0 = alpha I_7; `alpha` may be a traced value."""

    def init() -> RLSCounts:
        return RLSCounts(
            counts=jnp.zeros(N_ACTIONS, dtype),
            b=jnp.zeros(N_ACTIONS + 1, dtype),
            alpha=jnp.asarray(alpha, dtype),
        )

    def update(state: RLSCounts, x: jnp.ndarray, y: jnp.ndarray) -> RLSCounts:
        """Adds the sample (x_a, y): n_a += 1, b += y x_a (x must be an action input)."""
        return state._replace(counts=state.counts + x[..., :N_ACTIONS], b=state.b + y * x)

    return CountsPredictor(init=init, update=update)


def _arrowhead(state: RLSCounts) -> tuple[jnp.ndarray, jnp.ndarray, jnp.ndarray]:
    """(d [..., 6], g [..., 6], 1 + sum_a g_a [...]), summed in a fixed order."""
    d = state.alpha[..., None] + state.counts
    g = state.counts / d
    return d, g, 1.0 + ordered_sum(g)


def variances(state: RLSCounts) -> jnp.ndarray:
    """v_a = x_a^T A^-1 x_a for every action, [..., 6], in closed form.

    From the arrowhead inverse, v_a = 1/d_a + (1 - g_a)^2 / sigma with 1 - g_a = alpha / d_a,
    so v_a = (1 + (alpha / d_a) / (1 + sum g)) / d_a: a sum of positive terms, with no 1/alpha
    that cancels (reading v off A^-1 subtracts entries of order 1/alpha).
    """
    d, _, spread = _arrowhead(state)
    return (1.0 + (state.alpha[..., None] / d) / spread[..., None]) / d


def gains(state: RLSCounts) -> jnp.ndarray:
    """A^-1 x_a for every action, [..., 6, 7], in closed form: action part
    e_a / d_a - g / (d_a (1 + sum g)), bias part 1 / (d_a (1 + sum g)) (no 1/alpha term)."""
    d, g, spread = _arrowhead(state)
    scale = 1.0 / (d * spread[..., None])  # [..., 6]
    eye = jnp.eye(N_ACTIONS, dtype=d.dtype)
    action = eye / d[..., :, None] - g[..., None, :] * scale[..., :, None]
    return jnp.concatenate([action, scale[..., None]], axis=-1)


def inverse(state: RLSCounts) -> jnp.ndarray:
    """A^-1 [..., 7, 7] in closed form (the `RLSCounts` docstring). Its entries are of order
    1/alpha, so a quantity read off it may cancel in float32 at a small alpha; `variances`,
    `gains` and `weights` do not."""
    d, g, spread = _arrowhead(state)
    sigma = state.alpha * spread  # [...]
    eye = jnp.eye(N_ACTIONS, dtype=d.dtype)
    top = eye / d[..., :, None] + g[..., :, None] * g[..., None, :] / sigma[..., None, None]
    side = -g / sigma[..., None]  # [..., 6]
    corner = (1.0 / sigma)[..., None]
    upper = jnp.concatenate([top, side[..., :, None]], axis=-1)  # [..., 6, 7]
    lower = jnp.concatenate([side, corner], axis=-1)[..., None, :]  # [..., 1, 7]
    return jnp.concatenate([upper, lower], axis=-2)


def weights(state: RLSState | RLSCounts) -> jnp.ndarray:
    """w = A^-1 b, [..., 7]; for `RLSCounts` in closed form, without A^-1.

    b = sum y x_a holds the label sums beta_a in its first six entries (their total in the
    bias entry). With z_a = beta_a / d_a and the Schur complement alpha (1 + sum_a g_a) of
    the arrowhead A (the `RLSCounts` docstring):

        w_bias = sum_a z_a / (1 + sum_a g_a),  w_a = z_a - g_a w_bias.

    No term grows like 1/alpha, so a small alpha costs no precision.
    """
    if not isinstance(state, RLSCounts):
        return symmetric_matvec(state.a_inv, state.b)
    d, g, spread = _arrowhead(state)
    z = state.b[..., :N_ACTIONS] / d
    bias = ordered_sum(z) / spread
    return jnp.concatenate([z - g * bias[..., None], bias[..., None]], axis=-1)


def margin(state: RLSState | RLSCounts, x: jnp.ndarray) -> jnp.ndarray:
    """The RLS margin w . x; the prediction is sign(margin) (paper §III-C)."""
    return dot(weights(state), x)


def prob_stable(state: RLSState | RLSCounts, x: jnp.ndarray) -> jnp.ndarray:
    """Predicted probability of "stable", clip((1 + w . x) / 2, 0, 1) (SPEC §2)."""
    return jnp.clip((1.0 + margin(state, x)) / 2.0, 0.0, 1.0)


def confidence(state: RLSState | RLSCounts, x: jnp.ndarray) -> jnp.ndarray:
    """eta = sqrt(x^T A^-1 x), the confidence interval of Eq. (2)."""
    return jnp.sqrt(variance(state, x))


def variance(state: RLSState | RLSCounts, x: jnp.ndarray) -> jnp.ndarray:
    """v = x^T A^-1 x = eta^2 (for `RLSCounts`, x an action input: `variances` picked by x)."""
    if isinstance(state, RLSCounts):
        return dot(x[..., :N_ACTIONS], variances(state))
    return dot(x, symmetric_matvec(state.a_inv, x))


def learning_progress(state: RLSState | RLSCounts, x: jnp.ndarray) -> jnp.ndarray:
    """Eq. (4), eta^- - eta, known before trying x.

    With v = x^T A^-1 x, Sherman-Morrison gives x^T A_new^-1 x = v / (1 + v) whatever the
    label, so the progress of trying x is sqrt(v) - sqrt(v / (1 + v)) (SPEC §2).
    """
    return progress_from_variance(variance(state, x))


def progress_from_variance(v: jnp.ndarray) -> jnp.ndarray:
    """sqrt(v) - sqrt(v / (1 + v)), Eq. (4) as a function of v = x^T A^-1 x."""
    v = jnp.maximum(v, 0.0)
    root = jnp.sqrt(1.0 + v)
    # The same difference, written without cancellation for small v (float32).
    return jnp.sqrt(v) * v / (root * (1.0 + root))
