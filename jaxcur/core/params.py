"""The model's hyperparameters: the block-world's sizes and the agent's hyperparameters
(frozen dataclasses, checked when built), and their numeric part as a JAX pytree.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from jaxcur.core.checks import check_int, check_real, fail, is_int
from jaxcur.core.constants import MAX_BLOCKS, N_ACTIONS, REWARDS

if TYPE_CHECKING:  # JAX is imported where arrays are made (`agent_params`)
    import jax.numpy as jnp


# Keys added to the experiment's config after runs were recorded, with the value that
# reproduces those runs: a run's identity leaves them out at that value (`store.identity`).
LATER_KEYS = {"world.floor_actions": N_ACTIONS}


@dataclasses.dataclass(frozen=True)
class WorldConfig:
    """The simulated block-world (SPEC §1)."""

    n_blocks: int = 8  # N blocks
    max_height: int | None = None  # H: towers stop at H; states 0..H, placements 0..H-1; None = N
    # the actions available on the floor (height 0): 0..floor_actions-1. 6 (SPEC §2: every
    # action at every available height); 1 is the robot's floor, where attention admits the
    # floor as the one pair (0, 0) (jaxcur/configs/robot_world.yaml)
    floor_actions: int = N_ACTIONS

    def __post_init__(self) -> None:
        check_int("world.n_blocks", self.n_blocks, 2)
        if self.n_blocks > MAX_BLOCKS:
            fail(
                "world.n_blocks",
                self.n_blocks,
                f"expected an integer in [2, {MAX_BLOCKS}]: the compile time grows with it "
                f"(measured 15 s at 8, 45 s at 16, 86 s at 24, 280-410 s at 32 blocks)",
            )
        if self.max_height is not None and (
            not is_int(self.max_height) or not 2 <= self.max_height <= self.n_blocks
        ):
            fail(
                "world.max_height",
                self.max_height,
                f"expected null (= world.n_blocks) or an integer in [2, {self.n_blocks}] "
                f"(world.n_blocks={self.n_blocks})",
            )

        if not is_int(self.floor_actions) or not 1 <= self.floor_actions <= N_ACTIONS:
            fail(
                "world.floor_actions",
                self.floor_actions,
                f"expected an integer in [1, {N_ACTIONS}] (the actions 0..k-1 available on "
                f"the floor; {N_ACTIONS}: all of them)",
            )

    @property
    def heights(self) -> int:
        """H, the number of placement heights: max_height, or n_blocks if it is None."""
        return self.n_blocks if self.max_height is None else self.max_height


@dataclasses.dataclass(frozen=True)
class AgentConfig:
    """The curious agent's hyperparameters (SPEC §2, paper §III-C and §IV-A)."""

    alpha: float = 1.0  # RLS regularizer: A = alpha I + sum x x^T
    gamma: float = 0.9  # LSPI discount
    transition_lr: float | None = None  # Eq. (1) mu; None = 1/n (count-based)
    reward: str = "observed"  # "observed": LP last realised (SPEC §2); "expected": recomputed
    lspi_max_iter: int = 50  # cap on policy-iteration sweeps per step

    def __post_init__(self) -> None:
        check_real("agent.alpha", self.alpha)
        if self.alpha <= 0:
            fail("agent.alpha", self.alpha, "expected a number > 0")
        check_real("agent.gamma", self.gamma)
        if not 0 <= self.gamma < 1:
            fail("agent.gamma", self.gamma, "expected a number in [0, 1)")
        if self.transition_lr is not None:
            check_real("agent.transition_lr", self.transition_lr)
            if not 0 < self.transition_lr <= 1:
                fail(
                    "agent.transition_lr",
                    self.transition_lr,
                    "expected null (mu = 1/n) or a number in (0, 1]",
                )
        if self.reward not in REWARDS:
            fail("agent.reward", self.reward, f"expected one of {list(REWARDS)}")
        check_int("agent.lspi_max_iter", self.lspi_max_iter, 1)


HEADROOM = 2.0**10  # factor of room kept between 1/alpha^2 and the dtype's normal range


def alpha_range(dtype: str) -> tuple[float, float]:
    """The alphas `config.check_alpha` allows in `dtype`: [sqrt(H / max), 1 / sqrt(H tiny)].

    A^-1 starts at I/alpha; a Sherman-Morrison update (the references' form, and `rls.rls`)
    forms (A^-1 x)(A^-1 x)^T, entries up to 4/alpha^2 (x has two ones), and divides by
    1 + x^T A^-1 x (up to 1 + 2/alpha). So 1/alpha^2 must stay in the normal range
    [tiny, max] with room H = HEADROOM for those small factors: below the range it overflows
    to inf, above it the update underflows into subnormals (lost precision) or zero. The
    engine's closed forms (`rls.RLSCounts`) need less (v <= 2/alpha), so every alpha the
    engine runs also replays in the references.
    """
    info = np.finfo(dtype)
    return float(np.sqrt(HEADROOM / float(info.max))), float(1.0 / np.sqrt(HEADROOM * info.tiny))


def check_alpha(alpha: float, dtype: str, key: str = "agent.alpha") -> None:
    """Refuses an alpha the RLS predictor cannot represent safely in `dtype`.

    A^-1 starts at I/alpha and a Sherman-Morrison update (the references' form) forms
    products of its entries, up to 4/alpha^2: the allowed range `alpha_range(dtype)` keeps
    1/alpha^2 inside the dtype's normal range with room (float32 about [1.7e-18, 2.9e17],
    float64 about [2.4e-153, 2.1e152]).

    Raises:
      ConfigError: naming `key`, the value, the dtype and the allowed range.
    """
    low, high = alpha_range(dtype)
    if not low <= alpha <= high:
        fail(
            key,
            alpha,
            f"expected a number in [{low:.3g}, {high:.3g}] with dtype={dtype}, so that the "
            f"RLS prior A^-1 = I/alpha and its Sherman-Morrison products ~1/alpha^2 stay "
            f"inside {dtype}'s normal range",
        )


def exact_count_limit(dtype: str) -> int:
    """The first count the float dtype cannot hold exactly after an increment: 2^24 for
    float32, 2^53 for float64 (n + 1 rounds back to n from there)."""
    return 2 ** (int(np.finfo(np.dtype(dtype)).nmant) + 1)


STEP_LIMIT = 2**31 - 1  # the engine counts steps in int32 (its carry's t, the tables' step)


def check_steps(steps: int, chunk: int, dtype: str) -> None:
    """Refuses a run's `steps` before it starts where a chunk could not finish exactly: a
    predictor's count of tries can reach `steps`, and must stay below what `dtype` holds
    exactly (`exact_count_limit`, which `engine.numerics.check_counts` checks at each chunk's
    end), and the step counter, run past the end by up to a chunk, must fit int32.

    Raises:
      ConfigError: naming steps, the dtype and the limit.
    """
    limit = exact_count_limit(dtype)
    if steps >= limit:
        fail(
            "steps",
            steps,
            f"expected steps < {limit} with dtype={dtype}: a predictor's count of tries can "
            f"reach steps, and {dtype} holds counts exactly only below {limit}; lower steps"
            + (" or set dtype=float64" if dtype != "float64" else ""),
        )
    if steps + chunk > STEP_LIMIT:
        fail("steps", steps, f"expected steps + chunk <= {STEP_LIMIT} (steps count in int32)")


class AgentParams(NamedTuple):
    """The agent's numeric hyperparameters as data, so a sweep can vmap over them.

    transition_lr 0 encodes the count-based rate mu = 1/n of Eq. (1).
    """

    alpha: jnp.ndarray  # []
    gamma: jnp.ndarray  # []
    transition_lr: jnp.ndarray  # []


def agent_params(agent: AgentConfig, dtype: str = "float32") -> AgentParams:
    """The numeric part of an AgentConfig as arrays of `dtype`."""
    import jax.numpy as jnp

    lr = 0.0 if agent.transition_lr is None else agent.transition_lr
    return AgentParams(
        alpha=jnp.asarray(agent.alpha, dtype),
        gamma=jnp.asarray(agent.gamma, dtype),
        transition_lr=jnp.asarray(lr, dtype),
    )
