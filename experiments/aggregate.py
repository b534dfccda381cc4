"""Aggregates a sweep of experiments/fig5.py runs (a Hydra multirun) into one table and plots.

    python experiments/fig5.py -m agent.alpha=0.1,1 agent.gamma=0.5,0.9 hydra.sweep.dir=DIR
    python experiments/aggregate.py DIR
    python experiments/aggregate.py DIR --method optimistic

Finds the finished runs under DIR (any depth; a run is finished once it holds DONE.json,
and the unfinished ones are listed as skipped), and writes into DIR: sweep.parquet (one row
per run, method and seed: the run's overrides, final values and areas under the curves),
heatmap_final_distance.png and heatmap_distance_auc.png (mean over seeds over the swept
grid, one panel a method) and best_worst.png (the distance curves of the runs with the
lowest and highest mean final distance, for one method). Exits 2 if DIR does not exist or
holds no finished run, naming it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HEATMAPS = ("final_distance", "distance_auc")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dir", type=Path, help="sweep directory (hydra.sweep.dir) of fig5.py")
    parser.add_argument(
        "--method", help="method for best_worst.png (default: curiosity if run, else the first)"
    )
    return parser.parse_args(argv)


def fail(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    root: Path = args.dir
    if not root.is_dir():
        return fail(f"sweep directory {root} does not exist")

    # Imported here, not at the top: matplotlib loads slowly, and usage errors stay instant.
    import pandas as pd

    from jaxcur import plots, results

    finished, unfinished = results.finished_runs(root)
    print(f"found {len(finished)} finished run(s) under {root}")
    for run_dir in unfinished:
        print(f"skipped unfinished run {run_dir} (no {results.DONE})")
    if not finished:
        return fail(f"{root} holds no finished run (no directory with {results.DONE} under it)")
    try:
        table = results.sweep_table(root, finished)
    except ValueError as error:
        return fail(str(error))
    if table.empty:
        return fail(f"the finished runs under {root} hold no rows in their metrics.parquet")
    methods = plots.method_order(table["method"])
    method = args.method or plots.default_method(methods)
    if method not in methods:
        return fail(f"no finished run of {root} has method {method!r}; methods: {methods}")
    path = root / "sweep.parquet"
    results.write_atomic(path, lambda tmp: table.to_parquet(tmp, index=False))
    print(f"wrote {path} ({len(table)} rows)")

    def save(figure, path: Path) -> None:
        plots.save_png(figure, path)
        print(f"wrote {path}")

    swept = plots.swept_keys(table)
    print(f"swept keys: {', '.join(swept) if swept else 'none'}")
    for value in HEATMAPS:
        save(plots.sweep_heatmaps(table, value), root / f"heatmap_{value}.png")

    finals = table[table["method"] == method].groupby("run", sort=False)["final_distance"].mean()
    best, worst = str(finals.idxmin()), str(finals.idxmax())
    labels = {run: results.override_label(root / run) or run for run in (best, worst)}
    if best != worst and labels[best] == labels[worst]:
        labels = {run: f"{run}: {label}" for run, label in labels.items()}
    try:
        curves = {labels[run]: pd.read_csv(root / run / "curves.csv") for run in (best, worst)}
    except (OSError, ValueError) as error:
        return fail(f"cannot read the curves of {root / best} or {root / worst}: {error}")
    print(f"{method}: best run {best} (mean final distance {finals[best]:.4g})")
    print(f"{method}: worst run {worst} (mean final distance {finals[worst]:.4g})")
    figure = plots.best_worst_curves(curves, labels[best], labels[worst], method)
    save(figure, root / "best_worst.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
