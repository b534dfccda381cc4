"""A batched NumPy peer of the experiment: every seed advanced together, seeds on axis 0.

What a NumPy user would write instead of the one-seed reference (`jaxcur.reference.replay`): the
block world of SPEC §1 (paper §IV-A) as per-block stack/height arrays, one RLS predictor per
placement height in the closed forms of its counts (SPEC §2, paper §III-C: `A_s` is an
arrowhead matrix, as `jaxcur.core.rls.RLSCounts`; the one-seed reference keeps A^-1 by
Sherman-Morrison instead, so the two check each other), the learning
progress of Eq. (4) (`agent.reward` observed or expected), the transition model of Eq. (1),
and LSPI with tabular features, i.e. policy iteration with one batched `np.linalg.solve`
of the state-value system per sweep, swept until every seed has converged or hit
`agent.lspi_max_iter`. The metrics are SPEC §3's. A Python loop runs over steps and
policy-iteration sweeps only; nothing loops over seeds.

It computes in float64, as the reference does (the draws keep their own dtype and are
compared as they are, exactly as the reference compares them), so on the same draws
(`stacked_draws`) it gives the reference's trajectory and its metrics to rounding. The
benchmark times it (`rate`) beside the JAX engine.
"""

from __future__ import annotations

import time

import jax
import numpy as np

from jaxcur.core.constants import N_ACTIONS, TIE_TOLERANCE
from jaxcur.core.params import AgentConfig, WorldConfig
from jaxcur.core.world import FEATURE_DIM
from jaxcur.engine.experiment import seed_draws, seed_keys
from jaxcur.reference.replay import INPUTS  # x_a = onehot(a, 6) ++ [1], as rows

METHODS = ("random", "optimistic", "curiosity")


def stacked_draws(
    base_seed: int, seeds: int, n_blocks: int, steps: int, dtype: str
) -> dict[str, np.ndarray]:
    """Every draw of seeds 0..seeds-1 of `base_seed`, as `experiment.replay_draws` gives
    one seed's, stacked on a leading seeds axis (vmapped over the seed keys)."""
    with jax.enable_x64(dtype == "float64"):
        keys = seed_keys(base_seed, seeds)
        stacked = jax.vmap(lambda key: seed_draws(key, n_blocks, steps, dtype))(keys)
        return {name: np.asarray(value) for name, value in stacked.items()}


def choose(mask: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """Per row, the floor(u c)-th of its c candidates in index order (clamped to the last;
    u * c rounded in u's dtype), as `sampling.choose` (stream 2, SPEC §1), [seeds].

    Args:
      mask: [seeds, n] bool.
      noise: [seeds] uniform.
    """
    ranks = np.cumsum(mask, axis=-1) - mask  # True entries before each entry
    count = mask.sum(axis=-1)
    k = np.minimum((noise * count.astype(noise.dtype)).astype(np.int64), count - 1)
    return np.argmax(mask & (ranks == k[:, None]), axis=-1)


def policy_iteration(
    probs: np.ndarray, reward: np.ndarray, gamma: float, policy: np.ndarray, max_iter: int
) -> tuple[np.ndarray, np.ndarray]:
    """Warm-started policy iteration for every seed, height H absorbing with V(H) = 0.

    Args:
      probs: the transition model c, [seeds, H+1, 6, H+1].
      reward: R, [seeds, H+1, 6], row H zero.
      gamma: the discount.
      policy: the previous step's policy, [seeds, H+1].
      max_iter: the cap on sweeps.

    Returns:
      (Q of the last policy evaluated [seeds, H+1, 6], the improved policy [seeds, H+1]),
      as `reference.policy_iteration` returns them for each seed.
    """
    seeds, n = probs.shape[0], probs.shape[1] - 1
    heights = np.arange(n)
    eye = np.eye(n)
    model = np.ascontiguousarray(probs[:, :n, :, :n])  # [seeds, H, 6, H], rows into V(0..H-1)
    q_out = np.zeros_like(reward)
    policy_out = policy.copy()
    active = np.arange(seeds)  # the seeds still improving
    current = policy.copy()
    for iteration in range(max_iter):
        everyone = len(active) == seeds
        c, r = (model, reward) if everyone else (model[active], reward[active])
        pi = current[:, :n]
        c_pi = c[np.arange(len(active))[:, None], heights, pi]  # [active, H, H]
        r_pi = np.take_along_axis(r[:, :n], pi[..., None], axis=2)  # [active, H, 1]
        value = np.linalg.solve(eye - gamma * c_pi, r_pi)  # [active, H, 1]
        q = np.zeros((len(active), n + 1, N_ACTIONS))
        expected = (c.reshape(len(active), n * N_ACTIONS, n) @ value).reshape(-1, n, N_ACTIONS)
        q[:, :n] = r[:, :n] + gamma * expected
        kept = np.take_along_axis(q, current[..., None], axis=2)[..., 0]
        improve = kept < q.max(axis=2) - TIE_TOLERANCE
        improved = np.where(improve, q.argmax(axis=2), current)
        done = (improved == current).all(axis=1) | (iteration == max_iter - 1)
        q_out[active[done]] = q[done]
        policy_out[active[done]] = improved[done]
        active, current = active[~done], improved[~done]
        if len(active) == 0:
            break
    return q_out, policy_out


def run(
    draws: dict[str, np.ndarray], method: str, agent: AgentConfig, n_blocks: int = 8
) -> dict[str, np.ndarray]:
    """Every seed of the experiment together, in float64, for as many steps as the draws cover.

    Args:
      draws: `experiment.replay_draws`'s keys, each with a leading seeds axis
        (`stacked_draws`): true_model [seeds, H, 7], and target/pick/flip/fall/select_noise
        [seeds, T], one uniform per choice. H, the placement heights, is the true model's
        rows (world.max_height, default N; SPEC §1).
      method: one of METHODS.
      agent: hyperparameters.
      n_blocks: N, the blocks of the world; at least H.

    Returns:
      state, action, outcome (+1 stable, -1 falling), next_state, distance, margin_error,
      each [seeds, T], as `reference.run`'s Trajectory per seed, and initial [seeds, 2],
      (distance, margin_error) at step 0.

    Raises:
      ValueError: for a method other than METHODS, or draws that do not fit n_blocks.
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}: supported are {list(METHODS)}")
    true_model = np.asarray(draws["true_model"], np.float64)
    target_noise, pick_noise = draws["target_noise"], draws["pick_noise"]
    flip_noise, fall_noise = draws["flip_noise"], draws["fall_noise"]
    select_noise = draws["select_noise"]
    seeds, n = true_model.shape[:2]
    steps = flip_noise.shape[1]
    if n > n_blocks:
        raise ValueError(
            f"draws for {n} heights do not fit n_blocks={n_blocks} "
            "(heights must be at most n_blocks)"
        )
    observed = agent.reward == "observed"
    rows = np.arange(seeds)
    blocks = np.arange(n_blocks)
    levels = np.arange(n + 1)

    # the world (SPEC §1): each block's stack (named by its bottom block) and height
    stack = np.tile(blocks, (seeds, 1))
    height = np.ones((seeds, n_blocks), np.int64)
    # the learner (SPEC §2): b per height, the transition model and its counts (A_s is
    # alpha I + sum_a n[s, a] x_a x_a^T, in closed form from the counts)
    alpha = agent.alpha
    b = np.zeros((seeds, n, FEATURE_DIM))
    probs = np.full((seeds, n + 1, N_ACTIONS, n + 1), 1.0 / (n + 1))
    counts = np.zeros((seeds, n + 1, N_ACTIONS), np.int64)
    policy = np.zeros((seeds, n + 1), np.int64)
    reward = np.zeros((seeds, n + 1, N_ACTIONS))
    if method == "curiosity" and observed:
        prior = 2.0 / agent.alpha  # x^T A^-1 x at the prior, for every pair
        reward[:, :n] = np.sqrt(prior) - np.sqrt(prior / (1.0 + prior))
    w = np.zeros((seeds, n, FEATURE_DIM))  # w_s = A_s^-1 b_s, recomputed where A_s changes
    margin_target = np.clip(true_model @ INPUTS.T, -1.0, 1.0)  # [seeds, H, 6]

    def scores() -> tuple[np.ndarray, np.ndarray]:
        distance = ((w - true_model) ** 2).sum(axis=(1, 2))
        return distance, ((w @ INPUTS.T - margin_target) ** 2).sum(axis=(1, 2))

    def variances(tries: np.ndarray) -> np.ndarray:
        """v = x_a^T A^-1 x_a for the counts n_a [..., 6] of each predictor, [..., 6]:
        (1 + (alpha / d_a) / (1 + sum g)) / d_a, d = alpha + n, g = n / d."""
        d = alpha + tries
        return (1.0 + (alpha / d) / (1.0 + (tries / d).sum(axis=-1, keepdims=True))) / d

    out: dict[str, np.ndarray] = {
        key: np.zeros((seeds, steps), np.int64)
        for key in ("state", "action", "outcome", "next_state")
    }
    out |= {key: np.zeros((seeds, steps)) for key in ("distance", "margin_error")}
    initial = np.stack(scores(), axis=1)
    for t in range(steps):
        # the stack height of each block, its tops, and the available states
        same = stack[:, :, None] == stack[:, None, :]
        stack_height = np.where(same, height[:, None, :], 0).max(axis=2)
        top = height == stack_height
        present = (top[:, :, None] & (height[:, :, None] == levels)).any(axis=1)
        available = (present | (levels == 0)) & (levels < n)  # [seeds, H+1]

        # the reward table and the plan (SPEC §2)
        if method == "random":
            q = np.zeros((seeds, n + 1, N_ACTIONS))
        else:
            if method == "optimistic":
                reward[:, :n] = counts[:, :n] == 0
            elif not observed:
                v = variances(counts[:, :n])
                reward[:, :n] = np.sqrt(v) - np.sqrt(v / (1.0 + v))
            q, policy = policy_iteration(probs, reward, agent.gamma, policy, agent.lspi_max_iter)
        best = np.where(available[..., None], q, -np.inf).max(axis=(1, 2))
        candidates = available[..., None] & (q >= best[:, None, None] - TIE_TOLERANCE)
        s, a = np.divmod(choose(candidates.reshape(seeds, -1), select_noise[:, t]), N_ACTIONS)

        # the world executes (s, a), SPEC §1
        target = choose(top & (stack_height == s[:, None]), target_noise[:, t])
        target_stack = np.where(s > 0, stack[rows, target], -1)
        picked = choose(top & (stack != target_stack[:, None]), pick_noise[:, t])
        m = true_model[rows, s, a] + true_model[rows, s, N_ACTIONS]
        flip = flip_noise[:, t] < np.clip((1.0 - np.abs(m)) / 2.0, 0.0, 0.5)
        stable = (m >= 0) != flip
        keep = 1 + choose(blocks < s[:, None], fall_noise[:, t])
        falls = ((s > 0) & ~stable)[:, None]
        is_picked = blocks == picked[:, None]
        alone = is_picked | (falls & (stack == target_stack[:, None]) & (height > keep[:, None]))
        placed = ((s > 0) & stable)[:, None] & is_picked
        stack = np.where(placed, target_stack[:, None], np.where(alone, blocks, stack))
        height = np.where(placed, (s + 1)[:, None], np.where(alone, 1, height))
        s_next = np.where(s == 0, 1, np.where(stable, s + 1, keep))
        y = np.where(stable, 1.0, -1.0)

        # the learner: observed progress first (before the update), then RLS and Eq. (1)
        if method == "curiosity" and observed:
            v_sa = variances(counts[rows, s])[rows, a]  # x^T A^-1 x before the update
            reward[rows, s, a] = np.sqrt(v_sa) - np.sqrt(v_sa / (1.0 + v_sa))
        b_s = b[rows, s] + y[:, None] * INPUTS[a]
        b[rows, s] = b_s
        counts[rows, s, a] += 1
        # w_s = A_s^-1 b_s in closed form: w_bias = sum z / (1 + sum g), w_a = z_a - g_a w_bias
        d = alpha + counts[rows, s]  # [seeds, 6]
        g, z = counts[rows, s] / d, b_s[:, :N_ACTIONS] / d
        bias = z.sum(axis=1) / (1.0 + g.sum(axis=1))
        w[rows, s] = np.concatenate([z - g * bias[:, None], bias[:, None]], axis=1)
        mu = (
            np.full(seeds, agent.transition_lr)
            if agent.transition_lr is not None
            else 1.0 / counts[rows, s, a]
        )
        probs[rows, s, a] = (1 - mu)[:, None] * probs[rows, s, a] + mu[:, None] * (
            levels == s_next[:, None]
        )

        distance, margin_error = scores()
        for key, value in zip(
            out, (s, a, np.where(stable, 1, -1), s_next, distance, margin_error), strict=True
        ):
            out[key][:, t] = value
    return out | {"initial": initial}


def rate(seeds: int, steps: int, method: str = "curiosity") -> float:
    """Seed-steps per second of `run` with the default agent and world, on draws built
    beforehand (untimed) in float32, the benchmark's dtype."""
    n_blocks = WorldConfig().n_blocks
    draws = stacked_draws(0, seeds, n_blocks, steps, "float32")
    start = time.perf_counter()
    run(draws, method, AgentConfig(), n_blocks)
    return seeds * steps / (time.perf_counter() - start)
