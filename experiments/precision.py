"""How far float32 is from exact: curiosity runs at several alphas, each seed's final distance
as the float32 engine reports it against the same trajectory's distance recomputed in float64
(its counts and label sums are integers, so `rls.RLSCounts` holds them exactly; the weights are
solved again from the explicit A_s in rational arithmetic, which LAPACK cannot replace: at
alpha = 1e-12 A_s is too close to singular for it). The error is float32's arithmetic alone,
free of sampling noise. Prints one table row per alpha (docs/design.md quotes it).

    .venv/bin/python experiments/precision.py [seeds] [steps]
"""

from __future__ import annotations

import sys
from fractions import Fraction

import numpy as np

from jaxcur.reference import exact


def exact_distance(counts: np.ndarray, b: np.ndarray, u: np.ndarray, alpha: float) -> np.ndarray:
    """sum_s ||A_s^-1 b_s - u_s||^2, the solve exact, the rest in float64, [seeds]."""
    alpha_exact = Fraction(alpha)
    distance = np.zeros(len(counts))
    for seed, height in np.ndindex(counts.shape[:2]):
        w = exact.solve(counts[seed, height], b[seed, height], alpha_exact)
        distance[seed] += sum(
            (float(w_i) - float(u_i)) ** 2 for w_i, u_i in zip(w, u[seed, height], strict=True)
        )
    return distance


def main(seeds: int = 500, steps: int = 2000) -> None:
    import jax

    from jaxcur.config import ExperimentConfig
    from jaxcur.core.params import AgentConfig, agent_params
    from jaxcur.engine.experiment import make_run, seed_keys

    print(f"curiosity, {seeds} seeds x {steps} steps, float32; error = (f32 - exact) / exact")
    print("| alpha | mean distance, float32 | exact | mean error | max error over seeds |")
    print("|---|---|---|---|---|")
    config = ExperimentConfig(methods=("curiosity",), seeds=seeds, steps=steps)
    experiment = make_run(config, "curiosity")
    init = jax.jit(jax.vmap(experiment.init, in_axes=(0, None)))
    advance = jax.jit(jax.vmap(experiment.advance, in_axes=(0, None, None)), static_argnums=2)
    for alpha in (1e-12, 1e-6, 1e-4, 1e-2, 1.0, 1e4):
        params = agent_params(AgentConfig(alpha=alpha), "float32")
        carry, records = advance(init(seed_keys(0, seeds), params), params, steps)
        got = np.asarray(records.distance[:, -1], np.float64)
        predictors = carry.agent.predictors
        exact = exact_distance(
            np.asarray(predictors.counts).astype(int),
            np.asarray(predictors.b).astype(int),
            np.asarray(carry.true_model, np.float64),
            float(np.float32(alpha)),  # the alpha the float32 run used
        )
        error = (got - exact) / exact
        print(
            f"| {alpha:g} | {got.mean():.6g} | {exact.mean():.6g} | {error.mean():+.2e} | "
            f"{np.abs(error).max():.2e} |",
            flush=True,
        )


if __name__ == "__main__":
    main(*(int(arg) for arg in sys.argv[1:]))
