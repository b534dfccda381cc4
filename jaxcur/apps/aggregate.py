"""Aggregates finished runs (a Hydra multirun of jaxcur-fig5, vectorized sweeps) into one table.

    jaxcur-fig5 -m agent.alpha=0.1,1 agent.gamma=0.5,0.9 hydra.sweep.dir=DIR
    jaxcur-aggregate DIR
    jaxcur-aggregate DIR --method optimistic

Finds the finished runs under DIR (any depth; a run is finished once it holds DONE.json;
unfinished ones are listed as skipped), verifies each against its manifest (a missing or
changed file stops with exit 2, naming it), reads the fig5 runs and the grid points of
jaxcur-sweep runs (play runs are skipped with a note), and writes into DIR/aggregate/:
sweep.parquet (one row per run or grid point, method and seed: the resolved config values
of the keys some run overrode or that differ, final values and areas under the curves),
heatmap_final_distance.png and heatmap_distance_auc.png (mean over seeds over the first two
swept keys, one panel a method, a row of panels per value of any other swept key),
summary.csv (every configuration ranked per method, with its bootstrap interval and its
difference to the best; the best named by its parameters is printed) and best_worst.png (the
distance curves of the fig5 runs with the lowest and highest mean final distance, for one
method). Runs that differ in world, steps, seeds or dtype are aggregated apart, each group
into DIR/aggregate/<key>=<value>,.../. Runs of different code (commit, dirty flag or random
stream, as their markers record it: a sweep resumed after a code change) are named in a
warning; --strict refuses them. Exits 2 if DIR does not exist or holds no finished run to
aggregate, naming it, or with --strict where the runs' code differs (nothing written).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from jaxcur.apps.cli import (
    add_strict,
    argument_parser,
    check_code,
    fail,
    reports_write_errors,
)

PROG = "jaxcur-aggregate"  # its console script: usage lines and the provenance it records

HEATMAPS = ("final_distance", "distance_auc")
KINDS = ("fig5", "sweep")  # the run kinds with per-seed results (play runs are skipped)
OUT = "aggregate"  # the folder under DIR that gets the outputs (never a run's own files)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argument_parser(PROG, __doc__)
    parser.add_argument("dir", type=Path, help="sweep directory (hydra.sweep.dir) of jaxcur-fig5")
    parser.add_argument(
        "--method", help="method for best_worst.png (default: curiosity if run, else the first)"
    )
    add_strict(parser)
    return parser.parse_args(argv)


@reports_write_errors
def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    root: Path = args.dir
    if not root.is_dir():
        return fail(f"sweep directory {root} does not exist")

    # Imported here, not at the top: matplotlib loads slowly, and usage errors stay instant.

    from jaxcur.analysis import plots, sweep_tables
    from jaxcur.io import store

    finished, unfinished = store.finished_runs(root)
    for run_dir in unfinished:
        print(f"skipped unfinished run {run_dir} (no {store.DONE})")
    runs, markers = [], {}
    for run_dir in finished:
        try:
            marker = store.verify(run_dir)
        except store.CorruptRunError as error:
            return fail(str(error))
        if marker["kind"] in KINDS:
            runs.append((run_dir, marker["kind"]))
            markers[run_dir.relative_to(root).as_posix()] = marker
        else:
            print(
                f"note: skipped {run_dir}: a {marker['kind']} run has no seeds' results to "
                "aggregate"
            )
    print(f"found {len(runs)} finished run(s) to aggregate under {root}")
    if not runs:
        return fail(f"{root} holds no finished run to aggregate (fig5 or sweep, with {store.DONE})")
    if code := check_code(markers, args.strict):
        return code
    try:
        table = sweep_tables.sweep_table(root, runs)
    except ValueError as error:
        return fail(str(error))
    if table.empty:
        return fail(f"the finished runs under {root} hold no rows")
    methods = plots.method_order(table["method"])
    method = args.method or plots.default_method(methods)
    if method not in methods:
        return fail(f"no finished run of {root} has method {method!r}; methods: {methods}")
    groups = sweep_tables.comparable_groups(table)
    if len(groups) > 1:
        apart = sorted({part.split("=")[0] for label, _ in groups for part in label.split(",")})
        print(
            f"set apart: the runs differ in {', '.join(apart)}, which shape the metric; "
            f"each group is aggregated on its own ({len(groups)} groups)"
        )
    try:  # one writer of DIR/aggregate at a time
        held = store.lock(root / OUT)
    except store.RunRefusedError as error:
        return fail(str(error))
    with held:
        for label, rows in groups:
            out = root / OUT / label if label else root / OUT
            if label:
                print(f"\n== {label} ({rows['run'].nunique()} run(s) or grid point(s)) -> {out}")
            code = aggregate(root, out, rows.reset_index(drop=True), runs, method)
            if code:
                return code
    return 0


def aggregate(root: Path, out: Path, table: Any, runs: list, method: str) -> int:
    """One comparable group's outputs into `out`: its table, heatmaps, summary and the best
    and worst fig5 runs' curves."""
    import pandas as pd

    from jaxcur.analysis import plots, sweep_tables
    from jaxcur.io import files

    path = out / "sweep.parquet"
    files.write_atomic(path, lambda tmp: table.to_parquet(tmp, index=False))
    print(f"wrote {path} ({len(table)} rows)")

    def save(figure, path: Path) -> None:
        plots.save_png(figure, path)
        print(f"wrote {path}")

    swept = plots.swept_keys(table)
    print(f"swept keys: {', '.join(swept) if swept else 'none'}")
    for value in HEATMAPS:
        save(plots.sweep_heatmaps(table, value), out / f"heatmap_{value}.png")
    summary = sweep_tables.summary(table, swept, "final_distance")
    files.write_atomic(out / "summary.csv", lambda tmp: summary.to_csv(tmp, index=False))
    print("summary: final distance, mean over seeds, 95% bootstrap interval:")
    for line in sweep_tables.summary_lines(summary, swept, "final distance"):
        print(f"  {line}")
    print(f"wrote {out / 'summary.csv'}")

    with_curves = {run_dir.relative_to(root).as_posix() for run_dir, kind in runs if kind == "fig5"}
    chosen = table[(table["method"] == method) & table["run"].isin(with_curves)]
    if chosen.empty:
        print(f"note: no best_worst.png: no fig5 run (with curves) has method {method!r}")
        return 0
    finals = chosen.groupby("run", sort=False)["final_distance"].mean()
    best, worst = str(finals.idxmin()), str(finals.idxmax())
    labels = {run: run_label(table, run, swept) for run in (best, worst)}
    if best != worst and labels[best] == labels[worst]:
        labels = {run: f"{run}: {label}" for run, label in labels.items()}
    try:
        curves = {labels[run]: pd.read_csv(root / run / "curves.csv") for run in (best, worst)}
    except (OSError, ValueError) as error:
        return fail(f"cannot read the curves of {root / best} or {root / worst}: {error}")
    print(f"{method}: best run {best}: {labels[best]} (mean final distance {finals[best]:.4g})")
    print(f"{method}: worst run {worst}: {labels[worst]} (mean final distance {finals[worst]:.4g})")
    figure = plots.best_worst_curves(curves, labels[best], labels[worst], method)
    save(figure, out / "best_worst.png")
    return 0


def run_label(table: Any, run: str, keys: list[str]) -> str:
    """A run named by its swept keys' values (its path where nothing is swept)."""
    from jaxcur.analysis.sweep_tables import config_name

    return config_name(table[table["run"] == run].iloc[0], keys) if keys else run


if __name__ == "__main__":
    sys.exit(main())
