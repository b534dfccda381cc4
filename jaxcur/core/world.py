"""The simulated block-world of paper §IV-A, as pinned down by SPEC §1.

A configuration stores, for every block, the stack it belongs to and its height in it.
A stack is named by the index of its bottom block, so a block that goes to a fresh floor
spot simply names its own stack: that name is always free (a block that is not alone is
not a bottom, and a bottom block that is alone already owns it).

Every random choice "uniformly among candidates" goes through `sampling.choose`, so the
NumPy reference can replay a JAX run draw for draw.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxcur.core.constants import N_ACTIONS
from jaxcur.core.sampling import choose

FEATURE_DIM = N_ACTIONS + 1  # onehot(action, 6) ++ [bias]


class WorldState(NamedTuple):
    """Stack membership of every block."""

    stack: jnp.ndarray  # [n_blocks] int32, index of the bottom block of the block's stack
    height: jnp.ndarray  # [n_blocks] int32, 1 = on the floor


class WorldNoise(NamedTuple):
    """The world's random draws for one step, each one uniform in [0, 1) (`sampling.choose`)."""

    target: jnp.ndarray  # [], chooses the target stack (by its top block)
    pick: jnp.ndarray  # [], chooses the block to place
    flip: jnp.ndarray  # [], flips the true model's label, SPEC §1 "True model"
    fall: jnp.ndarray  # [], chooses k, the height a falling stack keeps


class Outcome(NamedTuple):
    """What executing one transition did."""

    stable: jnp.ndarray  # [] bool, the label y = +1
    next_state: jnp.ndarray  # [] int32, s'


def init(n_blocks: int) -> WorldState:
    """Every block alone on the floor: N stacks of height 1."""
    index = jnp.arange(n_blocks, dtype=jnp.int32)
    return WorldState(stack=index, height=jnp.ones(n_blocks, jnp.int32))


def noise_size(n_blocks: int) -> int:
    """How many uniforms one step of the world draws: one per choice, whatever N."""
    del n_blocks
    return len(WorldNoise._fields)


def noise_from_uniform(uniform: jnp.ndarray, n_blocks: int) -> WorldNoise:
    """Splits `noise_size(n_blocks)` uniforms into one step's WorldNoise."""
    return WorldNoise(*(uniform[i] for i in range(noise_size(n_blocks))))


def sample_noise(key: jax.Array, n_blocks: int, dtype: str = "float32") -> WorldNoise:
    """Draws one step's world noise, in one call to the generator."""
    return noise_from_uniform(jax.random.uniform(key, (noise_size(n_blocks),), dtype), n_blocks)


def sample_true_model(key: jax.Array, n_heights: int, dtype: str = "float32") -> jnp.ndarray:
    """The true model u_s ~ U[-1, 1]^7 for each placement height s = 0..H-1, [H, 7]."""
    return jax.random.uniform(key, (n_heights, FEATURE_DIM), dtype, minval=-1.0, maxval=1.0)


def features(action: jnp.ndarray, dtype: str = "float32") -> jnp.ndarray:
    """x_a = onehot(a, 6) ++ [1], the predictor input of paper §III-C."""
    return jnp.append(jax.nn.one_hot(action, N_ACTIONS, dtype=dtype), jnp.ones((), dtype))


def margins(weights: jnp.ndarray) -> jnp.ndarray:
    """w . x_a for every action: w[..., a] + w[..., bias], [..., 6]. Exact, as x_a = e_a + e_6."""
    return weights[..., :N_ACTIONS] + weights[..., N_ACTIONS:]


def stack_heights(state: WorldState) -> jnp.ndarray:
    """Height of the stack each block is in, [n_blocks]."""
    # Dense N x N comparison rather than a scatter: vmapped scatters run serially on CPU.
    same_stack = state.stack[:, None] == state.stack[None, :]
    return jnp.max(jnp.where(same_stack, state.height[None, :], 0), axis=1)


def is_top(state: WorldState) -> jnp.ndarray:
    """Whether each block is the top of its stack, [n_blocks] bool."""
    return state.height == stack_heights(state)


def signed_heights(state: WorldState) -> jnp.ndarray:
    """The paper's q: |q_j| = height of block j, positive iff block j is a top."""
    return jnp.where(is_top(state), state.height, -state.height)


def available_states(state: WorldState, max_height: int | None = None) -> jnp.ndarray:
    """{0} plus every stack height below H, as a mask over heights 0..H, [H+1] bool.

    H = `max_height` (default N = n_blocks): towers stop at height H (SPEC §1).
    """
    n_blocks = state.height.shape[0]
    limit = n_blocks if max_height is None else max_height
    heights = jnp.arange(limit + 1, dtype=jnp.int32)
    tops = is_top(state)
    present = heights == 0
    for j in range(n_blocks):  # an OR over blocks; a vmapped any-reduce is slow on CPU
        present = present | (tops[j] & (state.height[j] == heights))
    return present & (heights < limit)


def available_transitions(
    state: WorldState, max_height: int | None = None, floor_actions: int = N_ACTIONS
) -> jnp.ndarray:
    """Every (s, a) with s available, as a mask [H+1, 6] bool (H as in `available_states`),
    on the floor (s = 0) only the actions 0..floor_actions-1 (`WorldConfig.floor_actions`)."""
    available = available_states(state, max_height)
    mask = jnp.broadcast_to(available[:, None], (available.shape[0], N_ACTIONS))
    if floor_actions >= N_ACTIONS:
        return mask
    heights = jnp.arange(available.shape[0])[:, None]
    return mask & ((heights > 0) | (jnp.arange(N_ACTIONS)[None, :] < floor_actions))


def true_margin(true_model: jnp.ndarray, s: jnp.ndarray, a: jnp.ndarray) -> jnp.ndarray:
    """m = u_s . x_a, picked out by masks (exact) rather than a vmapped gather."""
    pair = (jnp.arange(true_model.shape[0])[:, None] == s) & (jnp.arange(N_ACTIONS) == a)
    return jnp.sum(jnp.where(pair, margins(true_model), 0.0))


def flip_probability(margin: jnp.ndarray) -> jnp.ndarray:
    """The probability that the label sign(m) is flipped, clip((1 - |m|)/2, 0, 1/2) (SPEC §1)."""
    return jnp.clip((1.0 - jnp.abs(margin)) / 2.0, 0.0, 0.5)


def outcome_label(margin: jnp.ndarray, flip_noise: jnp.ndarray) -> jnp.ndarray:
    """The stable label: sign(m) (sign(0) = +1) flipped with `flip_probability(m)`."""
    return (margin >= 0) != (flip_noise < flip_probability(margin))


def step(
    noise: WorldNoise,
    state: WorldState,
    s: jnp.ndarray,
    a: jnp.ndarray,
    true_model: jnp.ndarray,
) -> tuple[WorldState, Outcome]:
    """Executes the available transition (s, a), SPEC §1 "Executing" and "Outcome".

    Args:
      noise: this step's draws.
      state: the configuration before the placement.
      s: placement height, an available state.
      a: action 0..5.
      true_model: u, [H, 7], H = max_height (SPEC §1).

    Returns:
      The new configuration and the outcome (stable, s').
    """
    index = jnp.arange(state.height.shape[0], dtype=jnp.int32)
    heights = stack_heights(state)
    top = state.height == heights
    target = choose(top & (heights == s), noise.target)
    target_stack = jnp.where(s > 0, jnp.max(jnp.where(index == target, state.stack, -1)), -1)
    picked = choose(top & (state.stack != target_stack), noise.pick)
    stable = outcome_label(true_margin(true_model, s, a), noise.flip)

    placed = (s > 0) & stable
    keep = 1 + choose(index < s, noise.fall)  # k ~ U{1..s}, used only when falling
    topples = (s > 0) & ~stable & (state.stack == target_stack) & (state.height > keep)
    alone = topples | (index == picked)
    stack = jnp.where(alone, index, state.stack)
    height = jnp.where(alone, 1, state.height)
    stack = jnp.where(placed & (index == picked), target_stack, stack)
    height = jnp.where(placed & (index == picked), s + 1, height)
    next_state = jnp.where(s == 0, 1, jnp.where(stable, s + 1, keep)).astype(jnp.int32)
    return WorldState(stack, height), Outcome(stable=stable, next_state=next_state)
