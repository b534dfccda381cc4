"""Draws the paper's Fig. 6 and Fig. 7 from a run directory written by jaxcur-fig5.

    jaxcur-figures results/fig5/<date_time>
    jaxcur-figures DIR --method curiosity --seed 0 --window 25

Writes DIR/fig6.png (share of placements at each height over steps, one panel a method)
and, where the run traced some seeds (DIR/trace.parquet), DIR/fig7_METHOD_seedSEED.png
(learning progress and predicted P(stable) of every action at heights 1 and 2, for one
method and seed). --until STEP draws steps up to STEP only, --log-steps on a log step axis
(the early steps, where the methods part), and --window smooths Fig. 6; each option is in
the file names (fig6_w25_until500_log.png), so no figure overwrites another's.
Draws only from a finished run whose files match its manifest (DONE.json), and enters the
figures into that manifest. Other run kinds (sweep, play) are skipped with a note. Exits 2
on an unfinished run, or a missing, changed or unreadable input, naming it.
"""

from __future__ import annotations

import argparse
import sys
from functools import partial
from pathlib import Path

import yaml

from jaxcur.apps.cli import argument_parser, fail, positive_int

PROG = "jaxcur-figures"  # its console script: usage lines and the provenance it records

TRACE_NOTE = "rerun jaxcur-fig5 with trace_seeds=[0]"
NOT_DRAWN = {
    "sweep": "a vectorized sweep keeps final values only: nothing to draw (see jaxcur-aggregate)",
    "play": "a play run draws its own fig6.png and fig7.png when it finishes",
}


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argument_parser(PROG, __doc__)
    parser.add_argument("dir", type=Path, help="run directory written by jaxcur-fig5")
    parser.add_argument(
        "--method", help="method for Fig. 7 (default: curiosity if traced, else the first)"
    )
    parser.add_argument(
        "--seed", type=int, help="seed for Fig. 7 (default: the smallest traced seed)"
    )
    parser.add_argument(
        "--window",
        type=positive_int,
        default=1,
        help="centered rolling mean over this many steps for Fig. 6 (default 1: none)",
    )
    parser.add_argument(
        "--until", type=positive_int, help="draw steps 1..UNTIL only (default: the whole run)"
    )
    parser.add_argument(
        "--log-steps", action="store_true", help="a log step axis (the early steps in detail)"
    )
    return parser.parse_args(argv)


def suffix(args: argparse.Namespace) -> str:
    """The options that change a figure, as its file name carries them."""
    parts = [f"w{args.window}"] if args.window > 1 else []
    parts += [f"until{args.until}"] if args.until else []
    parts += ["log"] if args.log_steps else []
    return "".join(f"_{part}" for part in parts)


def n_blocks_of(config_path: Path) -> int:
    """The placement heights H of the run's world (config.yaml: world.max_height, else
    world.n_blocks); raises ValueError naming the file on a bad one."""
    try:
        config = yaml.safe_load(config_path.read_text())
    except (OSError, yaml.YAMLError) as error:
        raise ValueError(f"cannot read {config_path}: {error}") from error
    world = config.get("world") if isinstance(config, dict) else None
    n_blocks = world.get("n_blocks") if isinstance(world, dict) else None
    if not isinstance(n_blocks, int) or isinstance(n_blocks, bool) or n_blocks < 1:
        raise ValueError(f"{config_path} has no valid world.n_blocks (got {n_blocks!r})")
    assert isinstance(world, dict)  # n_blocks came from it
    max_height = world.get("max_height")
    return (
        max_height if isinstance(max_height, int) and not isinstance(max_height, bool) else n_blocks
    )


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    run_dir: Path = args.dir
    if not run_dir.is_dir():
        return fail(f"run directory {run_dir} does not exist")

    # Imported here, not at the top: matplotlib loads slowly, and usage errors stay instant.
    from jaxcur.analysis import compare, frames, plots, stats
    from jaxcur.io import files, store

    try:
        marker = compare.open_run(run_dir, PROG)
    except store.CorruptRunError as error:
        return fail(str(error))
    if marker["kind"] != "fig5":
        print(f"note: {run_dir} is a {marker['kind']} run: {NOT_DRAWN.get(marker['kind'], '')}")
        return 0
    metrics_path = run_dir / "metrics.parquet"
    try:
        n_blocks = n_blocks_of(run_dir / "config.yaml")
        metrics = files.read_parquet(metrics_path, columns=[*frames.ROW_KEYS, "state"])
    except (ValueError, OSError) as error:
        return fail(str(error))
    last = int(metrics["step"].max()) if len(metrics) else 0
    if args.until is not None and args.until > last:
        return fail(f"--until {args.until} is past the end of {run_dir}: its last step is {last}")
    if args.until is not None:
        metrics = metrics[metrics["step"] <= args.until]
    outputs = {}
    name = suffix(args)

    try:
        stages = stats.stage_shares(metrics, n_blocks, window=args.window)
        outputs[f"fig6{name}.png"] = plots.fig6(stages, n_blocks)
    except ValueError as error:
        return fail(f"{metrics_path}: {error}")

    trace_path = run_dir / "trace.parquet"
    if trace_path.is_file():
        try:
            trace = files.read_parquet(trace_path)
        except (ValueError, OSError) as error:
            return fail(f"cannot read {trace_path}: {error}")
        if trace.empty:
            return fail(f"{trace_path} has no rows; to record a trace, {TRACE_NOTE}")
        if args.until is not None:
            trace = trace[trace["step"] <= args.until]
        method = args.method or plots.default_method(plots.method_order(trace["method"]))
        seed = args.seed
        if seed is None:
            seeds = trace.loc[trace["method"].astype(str) == method, "seed"]
            seed = int(seeds.min()) if len(seeds) else 0  # no rows: fig7 names the method
        try:
            outputs[f"fig7_{method}_seed{seed}{name}.png"] = plots.fig7(trace, method, seed)
        except ValueError as error:
            return fail(f"{trace_path}: {error}")
        print(f"fig7: method {method}, seed {seed}")
    else:
        print(f"note: no {trace_path}, so no Fig. 7; to record a trace, {TRACE_NOTE}")
    if args.log_steps:
        for figure in outputs.values():
            for ax in figure.axes:
                if ax.get_xlabel().startswith(("step", "interaction")):
                    ax.set_xscale("symlog", linthresh=1.0)  # step 0 stays on the axis
    # The figures enter the run's manifest: verified with it, and never left behind as strays.
    try:
        store.add_outputs(
            run_dir,
            {name: partial(plots.save_png, figure) for name, figure in outputs.items()},
            by=PROG,
        )
    except (store.RunRefusedError, store.CorruptRunError, files.WriteError) as error:
        return fail(str(error))
    for name in outputs:
        print(f"wrote {run_dir / name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
