"""Lists the runs under directories: one row per run, described by its resolved config.

    jaxcur-runs results/
    jaxcur-runs results/sweeps/ab --where agent.gamma=0.9 --sort final.curiosity:desc
    jaxcur-runs results/ --format csv > runs.csv

Finds every run under each DIR (any depth: fig5 runs, Hydra multirun jobs, vectorized sweeps,
play runs, comparisons, ...), checks each finished one against its manifest, and prints one
row per run (and per grid point of a vectorized sweep) with: run (its directory), kind,
status (finished, unfinished, or corrupt: a file missing or changed, said under the table),
date (finished, or started while it runs), code (the commit it ran from, 9 digits, +dirty
where its tracked files had changes; unknown for a run from before markers recorded it),
stream (the random stream's version, SPEC §1), seeds, steps,
the config keys whose value differs between the listed rows (every key of the resolved
config, defaults included, spelled as the config spells it), and the final metric of each
method, mean [95% interval] over seeds. --where and --sort take any column: a config key
(agent.alpha), one of run, kind, status, date, code, stream, seeds, steps, or final.METHOD.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from jaxcur.apps.cli import argument_parser, fail, require_dirs

PROG = "jaxcur-runs"
FORMATS = ("table", "csv", "json")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argument_parser(PROG, __doc__)
    parser.add_argument("dirs", type=Path, nargs="+", help="directories to search for runs")
    parser.add_argument(
        "--where",
        nargs="+",
        default=[],
        metavar="KEY=VALUE",
        help="keep the rows where KEY has VALUE (as the config spells it: agent.alpha=0.1, "
        "world.max_height=null, status=finished); numbers compare as numbers",
    )
    parser.add_argument(
        "--sort",
        nargs="+",
        default=[],
        metavar="KEY",
        help="sort by these columns in turn (KEY:desc: descending; e.g. final.curiosity:desc)",
    )
    parser.add_argument(
        "--metric",
        choices=("distance", "margin_error"),
        default="distance",
        help="the final metric shown (default: distance)",
    )
    parser.add_argument(
        "--format", choices=FORMATS, default="table", help="output format (default: table)"
    )
    parser.add_argument(
        "--all-keys",
        action="store_true",
        help="show every config key, not only those that differ between the rows",
    )
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if code := require_dirs(args.dirs):
        return code
    for condition in args.where:
        if "=" not in condition:
            return fail(f"--where {condition!r} is not allowed: expected KEY=VALUE")

    from jaxcur.analysis import runs

    try:
        rows = runs.collect(args.dirs, args.metric)
        rows = runs.sort(runs.where(rows, args.where), args.sort)
    except ValueError as error:
        return fail(str(error))
    if not rows:
        return fail(f"no run under {', '.join(map(str, args.dirs))} matches")
    if args.all_keys:
        columns = [
            key
            for key in runs.keys_of(rows)
            if key not in runs.FIXED and not key.startswith("final.")
        ]
    else:
        columns = runs.differing(rows)
    if args.format == "json":
        print(json.dumps(runs.records(rows, columns), indent=1))
    elif args.format == "csv":
        import csv

        records = runs.records(rows, columns)
        writer = csv.DictWriter(sys.stdout, fieldnames=list(records[0]), lineterminator="\n")
        writer.writeheader()
        for record in records:
            writer.writerow({k: "" if v is None else v for k, v in record.items()})
    else:
        print(runs.table(rows, columns, args.metric))
        corrupt = [row for row in rows if row.problem]
        for row in corrupt:
            print(f"corrupt: {row.problem}")
        counts = {status: sum(row.status == status for row in rows) for status in runs.STATUSES}
        print(f"{len(rows)} row(s): " + ", ".join(f"{n} {s}" for s, n in counts.items() if n))
    return 0


if __name__ == "__main__":
    sys.exit(main())
