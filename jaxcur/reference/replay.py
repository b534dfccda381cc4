"""A plain NumPy, one-seed-at-a-time reference of the whole experiment (SPEC §1-3, §5).

Written independently of the JAX engine: stacks are Python lists, RLS keeps A itself and
inverts it, learning progress is eta before minus eta after, the signals of SPEC §5 are
computed from their definitions (the KL as the whole sum, the oracle as the expectation over
both labels of an explicit re-solve), and LSPI solves with LAPACK.
It takes the random draws explicitly, so it can replay a JAX run draw for draw
(`jaxcur.engine.experiment.replay_draws`); the tests compare the two, the benchmark times both.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jaxcur.core.constants import CURVE_METRICS, N_ACTIONS, TIE_TOLERANCE
from jaxcur.core.params import AgentConfig

INPUTS = np.concatenate([np.eye(N_ACTIONS), np.ones((N_ACTIONS, 1))], axis=1)  # x_a as rows


def choose(mask: np.ndarray, noise: np.floating) -> int:
    """The floor(u c)-th of the c candidates, in index order (clamped to the last), as
    `sampling.choose` (stream 2, SPEC §1): u * c is rounded in u's own dtype, as there."""
    candidates = np.flatnonzero(mask)
    if len(candidates) == 0:
        return 0
    u = np.asarray(noise)
    k = min(int(u * u.dtype.type(len(candidates))), len(candidates) - 1)
    return int(candidates[k])


class BlockWorld:
    """Stacks as lists of block indices, bottom first; towers stop at `max_height` (H,
    default n_blocks: SPEC §1)."""

    def __init__(
        self, n_blocks: int, stacks: list[list[int]] | None = None, max_height: int | None = None
    ) -> None:
        self.n_blocks = n_blocks
        self.max_height = n_blocks if max_height is None else max_height
        self.stacks = [[j] for j in range(n_blocks)] if stacks is None else stacks

    def available_states(self) -> set[int]:
        return {0} | {len(stack) for stack in self.stacks if len(stack) < self.max_height}

    def execute(
        self,
        s: int,
        a: int,
        true_model: np.ndarray,
        target_noise: np.floating,
        pick_noise: np.floating,
        flip_noise: np.floating,
        fall_noise: np.floating,
    ) -> tuple[bool, int]:
        """Places a block by the SPEC §1 rules; returns (stable, s')."""
        n = self.n_blocks
        tops = {stack[-1]: stack for stack in self.stacks}
        target = None
        if s > 0:
            heads = np.array([j in tops and len(tops[j]) == s for j in range(n)])
            target = tops[choose(heads, target_noise)]
        free = np.array([j in tops and tops[j] is not target for j in range(n)])
        picked = choose(free, pick_noise)
        tops[picked].pop()
        self.stacks = [stack for stack in self.stacks if stack]

        m = true_model[s, a] + true_model[s, N_ACTIONS]
        flip = flip_noise < min(max((1 - abs(m)) / 2, 0.0), 0.5)
        stable = (m >= 0) != flip
        if s == 0:
            self.stacks.append([picked])
            return stable, 1
        assert target is not None  # s > 0: the stack placed on
        if stable:
            target.append(picked)
            return stable, s + 1
        keep = 1 + choose(np.arange(n) < s, fall_noise)
        self.stacks.append([picked])
        self.stacks.extend([j] for j in target[keep:])
        del target[keep:]
        return stable, keep


def policy_iteration(
    probs: np.ndarray,
    reward: np.ndarray,
    gamma: float,
    policy: np.ndarray,
    max_iter: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Policy iteration on the model; the top height absorbing with value 0. Returns (Q, policy)."""
    n = probs.shape[0] - 1
    policy = policy.copy()
    for iteration in range(max_iter):
        c_pi = np.array([probs[s, policy[s], :n] for s in range(n)])
        r_pi = np.array([reward[s, policy[s]] for s in range(n)])
        value = np.linalg.solve(np.eye(n) - gamma * c_pi, r_pi)
        q = np.zeros_like(reward)
        q[:n] = reward[:n] + gamma * probs[:n, :, :n] @ value
        improved = policy.copy()
        for s in range(n + 1):
            if q[s, policy[s]] < q[s].max() - TIE_TOLERANCE:
                improved[s] = int(np.argmax(q[s]))
        if (improved == policy).all() or iteration == max_iter - 1:
            return q, improved
        policy = improved
    raise AssertionError("unreachable")


class Learner:
    """The NumPy learner: RLS keeping A itself (inverted on use), Eq. (1) and the counts."""

    def __init__(self, n: int, agent: AgentConfig) -> None:
        self.alpha = agent.alpha
        self.a_mat = np.stack([agent.alpha * np.eye(N_ACTIONS + 1)] * n)
        self.b = np.zeros((n, N_ACTIONS + 1))
        self.probs = np.full((n + 1, N_ACTIONS, n + 1), 1.0 / (n + 1))
        self.counts = np.zeros((n + 1, N_ACTIONS), int)

    def weights(self, s: int, extra: tuple[np.ndarray, float] | None = None) -> np.ndarray:
        """w_s = A_s^-1 b_s, or after one more sample (x, y) if `extra` is given."""
        a_mat, b = self.a_mat[s], self.b[s]
        if extra is not None:
            x, y = extra
            a_mat, b = a_mat + np.outer(x, x), b + y * x
        return np.linalg.solve(a_mat, b)

    def eta(self, s: int, a: int, tried: bool = False) -> float:
        """sqrt(x^T A_s^-1 x) (Eq. 2), or after one more try of x if `tried`."""
        x = INPUTS[a]
        a_mat = self.a_mat[s] + (np.outer(x, x) if tried else 0.0)
        return float(np.sqrt(x @ np.linalg.inv(a_mat) @ x))

    def progress(self, s: int, a: int) -> float:
        """Eq. (4): eta before minus eta after one more try of (s, a)."""
        return self.eta(s, a) - self.eta(s, a, tried=True)

    def update(self, s: int, a: int, y: float, s_next: int, transition_lr: float | None) -> None:
        x = INPUTS[a]
        self.a_mat[s] += np.outer(x, x)
        self.b[s] += y * x
        self.counts[s, a] += 1
        mu = transition_lr if transition_lr is not None else 1.0 / self.counts[s, a]
        n = len(self.probs) - 1
        self.probs[s, a] = (1 - mu) * self.probs[s, a] + mu * np.eye(n + 1)[s_next]


class RewardSignal:
    """A signal of SPEC §5, in NumPy: `table()` before a choice, `update(...)` before the
    learner's own update. Expected signals recompute `value(s, a)` for every pair; observed
    ones keep the value of the last try, starting at `first`."""

    observed = False
    plans = True

    def __init__(self, learner: Learner, agent: AgentConfig, true_model: np.ndarray) -> None:
        self.learner, self.agent, self.true_model = learner, agent, true_model
        n = learner.a_mat.shape[0]
        self.n = n
        self.last = np.zeros((n + 1, N_ACTIONS))
        self.last[:n] = self.first()

    def first(self) -> float:
        return 0.0

    def value(self, s: int, a: int) -> float:
        """An expected signal's R[s, a]."""
        return 0.0

    def realised(self, s: int, a: int, y: float, s_next: int) -> float:
        """An observed signal's value of the try (s, a, y, s') about to be learned."""
        return 0.0

    def table(self) -> np.ndarray:
        if self.observed:
            return self.last.copy()
        reward = np.zeros((self.n + 1, N_ACTIONS))
        reward[: self.n] = [[self.value(s, a) for a in range(N_ACTIONS)] for s in range(self.n)]
        return reward

    def update(self, s: int, a: int, y: float, s_next: int) -> None:
        if self.observed:
            self.last[s, a] = self.realised(s, a, y, s_next)


class Random(RewardSignal):
    plans = False


class Optimistic(RewardSignal):
    def value(self, s: int, a: int) -> float:
        return float(self.learner.counts[s, a] == 0)


class Curiosity(RewardSignal):
    def __init__(self, learner: Learner, agent: AgentConfig, true_model: np.ndarray) -> None:
        self.observed = agent.reward == "observed"
        super().__init__(learner, agent, true_model)

    def first(self) -> float:
        return self.learner.progress(0, 0)  # every pair at the prior has the same LP

    def value(self, s: int, a: int) -> float:
        return self.learner.progress(s, a)

    def realised(self, s: int, a: int, y: float, s_next: int) -> float:
        return self.learner.progress(s, a)


class InfoGain(RewardSignal):
    def value(self, s: int, a: int) -> float:
        return 0.5 * np.log(1.0 + self.learner.eta(s, a) ** 2)


class KL(RewardSignal):
    observed = True

    def __init__(self, learner: Learner, agent: AgentConfig, true_model: np.ndarray) -> None:
        super().__init__(learner, agent, true_model)
        self.visits = np.zeros((self.n + 1, N_ACTIONS, self.n + 1))

    def first(self) -> float:
        k = self.n + 1  # SPEC §5, with N + 1 = k outcomes
        return 2 / (k + 1) * np.log(2 * k / (k + 1)) + (k - 1) / (k + 1) * np.log(k / (k + 1))

    def realised(self, s: int, a: int, y: float, s_next: int) -> float:
        before = self.visits[s, a].copy()
        after = before + np.eye(self.n + 1)[s_next]
        self.visits[s, a] = after
        c = (before + 1) / (before.sum() + self.n + 1)
        c_new = (after + 1) / (after.sum() + self.n + 1)
        return float(np.sum(c_new * np.log(c_new / c)))


class ErrorReduction(RewardSignal):
    observed = True

    def first(self) -> float:
        return 1.0 - (self.agent.alpha / (self.agent.alpha + 2.0)) ** 2

    def realised(self, s: int, a: int, y: float, s_next: int) -> float:
        x = INPUTS[a]
        before = self.learner.weights(s) @ x
        after = self.learner.weights(s, (x, y)) @ x
        return float((y - before) ** 2 - (y - after) ** 2)


class Count(RewardSignal):
    def value(self, s: int, a: int) -> float:
        return 1.0 / np.sqrt(1.0 + self.learner.counts[s, a])


class TrueProgress(RewardSignal):
    def value(self, s: int, a: int) -> float:
        x, u = INPUTS[a], self.true_model[s]
        m = u @ x
        p_flip = min(max((1 - abs(m)) / 2, 0.0), 0.5)
        p_plus = 1 - p_flip if m >= 0 else p_flip
        now = np.sum((self.learner.weights(s) - u) ** 2)
        after = sum(
            p * np.sum((self.learner.weights(s, (x, y)) - u) ** 2)
            for y, p in ((1.0, p_plus), (-1.0, 1 - p_plus))
        )
        return float(now - after)


SIGNALS = {
    "random": Random,
    "optimistic": Optimistic,
    "curiosity": Curiosity,
    "info_gain": InfoGain,
    "kl": KL,
    "error_reduction": ErrorReduction,
    "count": Count,
    "true_progress": TrueProgress,
}


@dataclass
class Trajectory:
    """Per-step records of one seed, as `experiment.StepRecord`, plus step-0 metrics."""

    state: np.ndarray
    action: np.ndarray
    outcome: np.ndarray
    next_state: np.ndarray
    distance: np.ndarray
    margin_error: np.ndarray
    initial: np.ndarray  # (distance, margin_error) at step 0


def run(
    true_model: np.ndarray,
    target_noise: np.ndarray,
    pick_noise: np.ndarray,
    flip_noise: np.ndarray,
    fall_noise: np.ndarray,
    select_noise: np.ndarray,
    method: str,
    agent: AgentConfig,
    n_blocks: int = 8,
    floor_actions: int = N_ACTIONS,
) -> Trajectory:
    """One seed of the experiment, in float64, for as many steps as the draws cover.

    The world holds `n_blocks` blocks (N) and its towers stop at H, the true model's rows
    (world.max_height, default N; SPEC §1): the agent works over H heights.

    Args:
      true_model: u, [H, 7].
      target_noise, pick_noise, flip_noise, fall_noise, select_noise: [T] each, each
        step's draws, as `experiment.replay_draws` returns them (one uniform per choice).
      method: a key of SIGNALS.
      agent: hyperparameters.
      n_blocks: N.
      floor_actions: the actions 0..floor_actions-1 are available on the floor
        (`WorldConfig.floor_actions`; 6: all).
    """
    true_model = np.asarray(true_model, np.float64)
    n = true_model.shape[0]
    steps = len(flip_noise)
    world = BlockWorld(n_blocks, max_height=n)
    learner = Learner(n, agent)
    signal = SIGNALS[method](learner, agent, true_model)
    policy = np.zeros(n + 1, int)

    def scores() -> tuple[float, float]:
        w = np.stack([learner.weights(s) for s in range(n)])
        margin_target = np.clip(true_model @ INPUTS.T, -1, 1)
        return float(((w - true_model) ** 2).sum()), float(
            ((w @ INPUTS.T - margin_target) ** 2).sum()
        )

    out = {key: np.zeros(steps) for key in CURVE_METRICS}
    out |= {key: np.zeros(steps, int) for key in ("state", "action", "outcome", "next_state")}
    initial = np.array(scores())
    for t in range(steps):
        available = np.zeros((n + 1, N_ACTIONS), bool)
        available[sorted(world.available_states())] = True
        available[0, floor_actions:] = False
        if signal.plans:
            reward = signal.table()
            q, policy = policy_iteration(
                learner.probs, reward, agent.gamma, policy, agent.lspi_max_iter
            )
        else:
            q = np.zeros((n + 1, N_ACTIONS))
        best = q[available].max()
        flat = choose((available & (q >= best - TIE_TOLERANCE)).reshape(-1), select_noise[t])
        s, a = divmod(flat, N_ACTIONS)

        stable, s_next = world.execute(
            s, a, true_model, target_noise[t], pick_noise[t], flip_noise[t], fall_noise[t]
        )
        y = 1.0 if stable else -1.0
        signal.update(s, a, y, s_next)
        learner.update(s, a, y, s_next, agent.transition_lr)

        distance, margin_error = scores()
        for key, value in zip(
            out, (distance, margin_error, s, a, 1 if stable else -1, s_next), strict=True
        ):
            out[key][t] = value
    return Trajectory(initial=initial, **out)
