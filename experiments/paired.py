"""Paired differences between two methods of one fig5 run, per step, over seeds.

    python experiments/paired.py results/fig5/<date_time>
    python experiments/paired.py DIR --method curiosity --baseline optimistic --until 100

The methods of a run share their seeds (seed i has the same true model in every method),
so `method - baseline` is taken seed by seed, with a 95% normal interval of its mean per
step (`jaxcur.results.paired_frame`). Prints, for distance and margin error, where the
baseline is ahead (mean difference > 0) and significantly ahead (interval above 0) up to
step `--until`, the last step it is significantly ahead, the step from which `method` is
significantly ahead at every later step, and a table at chosen steps. Writes DIR/paired.csv
(every step, both metrics) and DIR/paired.png (the differences with their band over
steps 1..2 x UNTIL) and enters them into the run's manifest. Reads only a finished
run whose files match its manifest; exits 2 otherwise, naming the problem.
"""

from __future__ import annotations

import argparse
import sys
from functools import partial
from pathlib import Path

import pandas as pd

SHOWN = (1, 5, 10, 15, 20, 30, 40, 50, 60, 80, 100, 200, 500, 1000, 2000)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dir", type=Path, help="run directory written by experiments/fig5.py")
    parser.add_argument("--method", default="curiosity", help="default: curiosity")
    parser.add_argument("--baseline", default="optimistic", help="default: optimistic")
    parser.add_argument("--until", type=int, default=100, help="early phase: steps 1..UNTIL")
    return parser.parse_args(argv)


def fail(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return 2


def describe(paired: pd.DataFrame, method: str, baseline: str, until: int) -> list[str]:
    """The crossover in words: where `baseline` leads early and where `method` takes over."""
    early = paired[paired["step"] <= until]
    ahead = early.loc[early["mean"] > 0, "step"].tolist()
    significant = early.loc[early["lo"] > 0, "step"].tolist()
    behind = paired["hi"] < 0  # method significantly ahead
    # the first step from which `method` is significantly ahead at every later step
    tail = behind[::-1].cummin()[::-1]
    takeover = int(paired.loc[tail, "step"].min()) if tail.any() else None
    return [
        f"{baseline} ahead (mean) at {len(ahead)} of steps 1..{until}"
        + (f", the last at step {ahead[-1]}" if ahead else ""),
        f"{baseline} significantly ahead (95%) at {len(significant)} of steps 1..{until}"
        + (f": steps {significant[0]}..{significant[-1]}" if significant else ""),
        f"{method} significantly ahead at every step from step {takeover}"
        if takeover is not None
        else f"{method} is not significantly ahead through the last step",
    ]


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    run_dir: Path = args.dir
    if not run_dir.is_dir():
        return fail(f"run directory {run_dir} does not exist")
    from jaxcur import plots, results, store

    try:
        marker = store.verify(run_dir)
    except store.CorruptRunError as error:
        return fail(f"{error}; paired differences are read from finished runs only")
    if marker["kind"] != "fig5":
        return fail(f"{run_dir} is a {marker['kind']} run; paired.py reads fig5 runs")
    metrics_path = run_dir / "metrics.parquet"
    try:
        metrics = results.read_parquet(
            metrics_path, columns=["method", "seed", "step", *results.CURVE_METRICS]
        )
        frames = []
        for metric in results.CURVE_METRICS:
            paired = results.paired_frame(metrics, args.method, args.baseline, metric)
            frames.append(paired.assign(metric=metric))
    except (ValueError, OSError) as error:
        return fail(f"{metrics_path}: {error}")
    table = pd.concat(frames, ignore_index=True)
    table.insert(0, "comparison", f"{args.method} - {args.baseline}")
    n_seeds = int(table["n_seeds"].max())
    print(
        f"{args.method} - {args.baseline}, paired over {n_seeds} seeds (negative: "
        f"{args.method} ahead), mean [95% interval]:"
    )
    for metric, paired in table.groupby("metric", sort=False):
        print(f"\n{metric}:")
        for line in describe(paired.reset_index(drop=True), args.method, args.baseline, args.until):
            print(f"  - {line}")
        shown = paired[paired["step"].isin(SHOWN)]
        for row in shown.itertuples():
            print(f"  step {row.step:>5}: {row.mean:+.3f} [{row.lo:+.3f}, {row.hi:+.3f}]")
    figure = plots.paired(table, until=2 * args.until)
    store.add_outputs(
        run_dir,
        {
            "paired.csv": lambda tmp: table.to_csv(tmp, index=False),
            "paired.png": partial(plots.save_png, figure),
        },
        by="experiments/paired.py",
    )
    print(
        f"\nwrote {run_dir / 'paired.csv'} and {run_dir / 'paired.png'} (steps 1..{2 * args.until})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
