"""LSPI with a model (Lagoudakis & Parr 2003, LSTDQ-model), paper §III-C "Updating the
Values and Policy", with tabular features phi(s, a) = e_(s,a) (SPEC §2).

With tabular features LSTDQ-model solves Q = R + gamma P_pi Q exactly, so LSPI is policy
iteration. Because Q(s, a) = R(s, a) + gamma sum_s' c(s'|s, a) V(s') with V(s') =
Q(s', pi(s')), the 6(N+1)-dimensional LSTDQ system has the same fixed point as the
N-dimensional value system V = R_pi + gamma C_pi V over the non-absorbing heights 0..N-1
(height N is absorbing with zero reward, so V(N) = 0). We solve the small one; the tests
check it against the general LSTDQ form.

Every function here is written for one example, indexing leading axes only, so each array
may also carry one trailing batch axis. `plan` uses that under vmap (a custom batching
rule): it moves the seeds to the last axis, where every per-seed scalar becomes a
contiguous vector that XLA vectorizes, instead of a strided slice of a batch-major array.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxcur.core.constants import TIE_TOLERANCE


class Plan(NamedTuple):
    """The result of planning."""

    q: jnp.ndarray  # [N+1, 6], Q of the evaluated policy; row N (absorbing) is 0
    policy: jnp.ndarray  # [N+1] int32, greedy in q, the warm start for the next step
    iterations: jnp.ndarray  # [] int32, policy evaluations done


def solve_dominant(m: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
    """Solves m x = b by Gauss-Jordan elimination without pivoting.

    Exact for any m whose rows are strictly diagonally dominant, as I - gamma C_pi is for
    a substochastic C_pi and gamma < 1; no pivoting is then needed for stability.

    Unrolled over the n pivots, each step on the whole augmented matrix [m | b]: the pivot
    row is divided by its pivot and subtracted from every other row, so after n steps the
    last column is x and there is no back-substitution. Each step compiles to two kernels
    (the pivot, then the update of the whole matrix), 2n in all: on CPU a kernel's launch
    costs more than the arithmetic of a 128-seed group, so this is faster than the rolled
    elimination and back-substitution it replaced (docs/performance.md). Every entry gets
    elementwise operations only, so a seed's bits do not depend on its batch.

    Args:
      m: [n, n, *batch].
      b: [n, *batch].
    """
    n = m.shape[0]
    augmented = jnp.concatenate([m, b[:, None]], axis=1)  # [n, n+1, *batch]
    for k in range(n):
        row = augmented[k] / augmented[k, k]  # [n+1, *batch]
        # columns < k of the other rows are never read again: they need not be exact zeros
        augmented = (augmented - augmented[:, k][:, None] * row[None]).at[k].set(row)
    return augmented[:, n]


def select_actions(table: jnp.ndarray, policy: jnp.ndarray) -> jnp.ndarray:
    """table[s, policy[s]] for every s, by a chain of selects (exact; no gather).

    Args:
      table: [n, 6, *rest, *batch].
      policy: [n, *batch] int32.
    """
    chosen = table[:, 0]
    between = tuple(range(1, 1 + chosen.ndim - policy.ndim))
    for a in range(1, table.shape[1]):
        chosen = jnp.where(jnp.expand_dims(policy == a, between), table[:, a], chosen)
    return chosen


def evaluate(
    probs: jnp.ndarray, reward: jnp.ndarray, policy: jnp.ndarray, gamma: jnp.ndarray
) -> jnp.ndarray:
    """Q of `policy` under the model (c, R): the LSTDQ-model fixed point.

    Args:
      probs: c, [N+1, 6, N+1, *batch].
      reward: R, [N+1, 6, *batch].
      policy: pi, [N+1, *batch] int32.
      gamma: discount in [0, 1), [] or [*batch].

    Returns:
      Q, [N+1, 6, *batch], with Q(N, .) = 0.
    """
    n = probs.shape[0] - 1
    q_live = _evaluate_live(probs, reward, policy[:n], gamma)
    return jnp.concatenate([q_live, jnp.zeros_like(reward[n:])], axis=0)


def _evaluate_live(
    probs: jnp.ndarray, reward: jnp.ndarray, policy_live: jnp.ndarray, gamma: jnp.ndarray
) -> jnp.ndarray:
    """`evaluate` without the absorbing row N: Q(0..N-1, .), [N, 6, *batch]."""
    n = probs.shape[0] - 1
    c_live = probs[:n, :, :n]  # transitions into the absorbing height N carry V(N) = 0
    c_pi = select_actions(c_live, policy_live)
    r_pi = select_actions(reward[:n], policy_live)
    eye = jnp.eye(n, dtype=probs.dtype).reshape((n, n) + (1,) * (c_pi.ndim - 2))
    value = solve_dominant(eye - gamma * c_pi, r_pi)
    expected = c_live[:, :, 0] * value[0]
    for t in range(1, n):
        expected = expected + c_live[:, :, t] * value[t]
    return reward[:n] + gamma * expected


def improve(q: jnp.ndarray, policy: jnp.ndarray) -> jnp.ndarray:
    """Greedy policy; keeps the current action when it is within TIE_TOLERANCE of the best,
    so that policy iteration cannot cycle among equally good policies.

    Args:
      q: [N+1, 6, *batch].
      policy: [N+1, *batch] int32.
    """
    # argmax (first on ties) by elementwise max and compares, each value read once per
    # use: XLA's variadic argmax reduce is slow on CPU.
    n_actions = q.shape[1]
    best_q = q[:, 0]
    for a in range(1, n_actions):
        best_q = jnp.maximum(best_q, q[:, a])
    best = jnp.full(policy.shape, n_actions - 1, jnp.int32)
    for a in reversed(range(n_actions - 1)):
        best = jnp.where(q[:, a] == best_q, a, best)
    current = select_actions(q, policy)
    return jnp.where(current >= best_q - TIE_TOLERANCE, policy, best)


def _policy_iteration(
    probs: jnp.ndarray,
    reward: jnp.ndarray,
    gamma: jnp.ndarray,
    policy: jnp.ndarray,
    max_iter: jnp.ndarray,
) -> Plan:
    """`plan` on arrays that may carry one trailing batch axis; a seed that has converged
    (or hit the cap) keeps its result while the others iterate."""

    # The loop works on heights 0..N-1 only: row N is absorbing, Q(N, .) = 0, and its
    # policy entry never changes (every action ties).
    n = probs.shape[0] - 1

    def active(carry: tuple) -> jnp.ndarray:
        policy, _, improved, iterations = carry
        changed = jnp.any(improved != policy, axis=0)
        return (iterations == 0) | (changed & (iterations < max_iter))

    def body(carry: tuple) -> tuple:
        policy, q, improved, iterations = carry
        going = active(carry)
        # improve reads the Q the carry keeps (a converged seed's improvement is dropped),
        # so the evaluation's kernel is not fused twice, once into each of its two uses
        q = jnp.where(going, _evaluate_live(probs, reward, improved, gamma), q)
        improved_next = improve(q, improved)
        return (
            jnp.where(going, improved, policy),
            q,
            jnp.where(going, improved_next, improved),
            iterations + going.astype(jnp.int32),
        )

    # The first evaluation runs inside the loop too, so the inputs reach it as whole
    # buffers rather than fused (and re-read) into its kernels.
    iterations = jnp.zeros(policy.shape[1:], jnp.int32)
    init = (policy[:n], jnp.zeros_like(reward[:n]), policy[:n], iterations)
    carry = jax.lax.while_loop(lambda carry: jnp.any(active(carry)), body, init)
    _, q, improved, iterations = carry
    return Plan(
        q=jnp.concatenate([q, jnp.zeros_like(reward[n:])], axis=0),
        policy=jnp.concatenate([improved, policy[n:]], axis=0),
        iterations=iterations,
    )


@jax.custom_batching.custom_vmap
def _planner(probs, reward, gamma, policy, max_iter):
    return _policy_iteration(probs, reward, gamma, policy, max_iter)


@_planner.def_vmap
def _planner_batched(axis_size, in_batched, probs, reward, gamma, policy, max_iter):
    """The vmap rule: seeds to the last axis, one batched policy iteration, seeds back."""

    def seeds_last(x: jnp.ndarray, batched: bool) -> jnp.ndarray:
        x = jnp.moveaxis(x, 0, -1) if batched else x[..., None]
        return jnp.broadcast_to(x, (*x.shape[:-1], axis_size))

    args = (probs, reward, gamma, policy, max_iter)
    probs, reward, gamma, policy, max_iter = (
        seeds_last(x, batched) for x, batched in zip(args, in_batched, strict=True)
    )
    out = _policy_iteration(probs, reward, gamma, policy, max_iter)
    return Plan(*(jnp.moveaxis(x, -1, 0) for x in out)), Plan(True, True, True)


def plan(
    probs: jnp.ndarray,
    reward: jnp.ndarray,
    gamma: jnp.ndarray,
    policy: jnp.ndarray,
    max_iter: int,
) -> Plan:
    """Policy iteration on (c, R), warm-started from `policy`, at most `max_iter` sweeps.

    Args:
      probs: c, [N+1, 6, N+1].
      reward: R, [N+1, 6].
      gamma: discount in [0, 1).
      policy: the previous step's policy, [N+1] int32.
      max_iter: cap on policy evaluations.
    """
    gamma = jnp.asarray(gamma, probs.dtype)
    return _planner(probs, reward, gamma, policy, jnp.asarray(max_iter, jnp.int32))
