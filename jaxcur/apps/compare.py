"""Compares finished runs over seeds with rliable's statistics: intervals, IQM, P(improvement).

    jaxcur-compare results/fig5/<date_time>
    jaxcur-compare results/signals/<date_time> --threshold 6 --against curiosity
    jaxcur-compare results/robot_world/<date_time> results/play/* --until 60
    jaxcur-compare results/play/* --window 9          # robot play runs, a seed each
    jaxcur-compare DIR_A DIR_B --out results/compare/a_vs_b

Reads the finished runs at or under each DIR (fig5 runs, vectorized sweeps, robot play runs;
bench and perception_eval runs and unfinished runs are skipped with a note; a finished run
whose files do not match its manifest stops it with exit 2, naming the file). Per method
(a fig5 method, a sweep's method at a grid point, or the play runs of one config, a seed a
run) and per point (chosen steps, default 100, 500 and the final step, and the area under the
curve), it computes with `jaxcur.analysis.stats`:

- the mean and the IQM with 95% stratified percentile-bootstrap intervals;
- for every pair (or each method against `--against METHOD`), the difference (paired over
  seeds that share a true model: same world, dtype and base seed; otherwise unpaired) and
  the probability of improvement, with intervals;
- the steps each seed takes to bring the metric to `--threshold` (default H, the placement
  heights: 8 at N = 8), median and share reached.

Seeds of runs of one world, dtype and base seed share their true models: differences over
them are paired, on the seeds the two runs have in common (a 100-seed and a 200-seed run
share seeds 0..99; the output says so). A `--steps` past a run's end, or a non-finite value
(named by run, method, seed and step), is an error before any output is written.

It prints stats.md and writes into OUT (default results/compare/<date_time>, a run of the
results store, kind "compare", identified by its inputs' manifests and these options):
stats.csv (every statistic), stats.md (the tables, to paste into a paper), curves.png (mean
curves with bootstrap bands), paired.png (each pair's difference over steps with its band:
where it crosses zero, one overtakes the other), profiles.png (performance profiles at each
point), stages.png and stages.csv (the share of seeds placing at each height per step, the
paper's Fig. 6 as a population) and paired.csv, curves.csv. Beyond 6 groups (a study) and
without --against, every group is compared with the best by mean final value instead of in
every pair: stats.md opens with the ranked table (each group's interval, its difference to
the best and P(lower than the best), with intervals), ranked.csv and ranked.png (the ranked
intervals, readable at 30 groups and more), and the curves, paired differences, profiles and
stages show the 6 best. Groups are named by method and the parameters that differ between them
('curiosity [agent.alpha=0.5]'); `--against METHOD` compares each group with that method's
group of the same parameters (each grid point's curiosity with its own optimistic).
`--by KEY ...` groups by method and those keys instead, pooling the runs that agree on them
(replicate runs of other base seeds: their seeds together, unpaired); it refuses to pool runs
of another world, steps or dtype, or runs that share seeds.

Runs of different code (commit, dirty flag or random stream, as their markers record it) are
named in a warning; --strict refuses them. Exits 2 on bad options, a missing DIR, nothing to
compare, runs of different code with --strict (nothing written), or an output directory that
holds another run.
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import sys
from pathlib import Path

from jaxcur.apps.cli import (
    add_strict,
    argument_parser,
    check_code,
    fail,
    positive_int,
    reports_write_errors,
    require_dirs,
)
from jaxcur.core.constants import CURVE_METRICS

PROG = "jaxcur-compare"  # its console script: usage lines and the provenance it records

DEFAULT_STEPS = ("100", "500", "final")


def point(text: str) -> int | str:
    if text == "final":
        return text
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not allowed: expected a step (an integer >= 1) or 'final'"
        )
    return value


def finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if value != value or value in (float("inf"), float("-inf")):
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: expected a finite number")
    return value


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argument_parser(PROG, __doc__)
    parser.add_argument("dirs", type=Path, nargs="+", help="run directories, or roots of runs")
    parser.add_argument(
        "--steps",
        type=point,
        nargs="+",
        default=None,
        help="steps of the table (integers, or 'final'; default: 100 500 final, the steps past "
        "a run's end left out); AUC is added. A step past the end of a run is an error",
    )
    parser.add_argument(
        "--metric",
        default="distance",
        choices=CURVE_METRICS,
        help="the lower-is-better metric compared (default: distance)",
    )
    parser.add_argument(
        "--threshold",
        type=finite_float,
        default=None,
        help="steps to bring the metric to at most this (default: H, the runs' placement "
        "heights, 8 at N = 8; required where the runs' H differ)",
    )
    parser.add_argument(
        "--resamples", type=positive_int, default=2000, help="bootstrap resamples (default 2000)"
    )
    parser.add_argument("--seed", type=int, default=0, help="the bootstrap's seed (default 0)")
    parser.add_argument(
        "--window",
        type=positive_int,
        default=1,
        help="centred rolling mean over this many steps for stages.png (default 1: none)",
    )
    parser.add_argument(
        "--against",
        metavar="METHOD",
        help="compare each group with this one only, or with this method's group of the same "
        "parameters (each grid point against its own baseline); default: every pair",
    )
    parser.add_argument(
        "--until",
        type=positive_int,
        help="compare steps 1..UNTIL only ('final' and AUC end there; e.g. the length of the "
        "robot runs set beside a fig5 run)",
    )
    parser.add_argument(
        "--by",
        metavar="KEY",
        nargs="+",
        help="group by method and these config keys (e.g. agent.alpha): runs that agree on them "
        "are pooled, their seeds together (replicates of other base seeds); default: every "
        "configuration its own group",
    )
    parser.add_argument(
        "--out", type=Path, help="output directory (default results/compare/<date_time>)"
    )
    add_strict(parser)
    return parser.parse_args(argv)


@reports_write_errors
def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if code := require_dirs(args.dirs):
        return code

    # Imported here, not at the top: pandas and matplotlib load slowly; usage errors stay instant.
    import numpy as np
    import pandas as pd

    from jaxcur.analysis import compare, plots, stats
    from jaxcur.io import store

    try:
        groups, notes = compare.read_groups(args.dirs, args.metric)
    except (FileNotFoundError, store.CorruptRunError, ValueError) as error:
        return fail(str(error))
    if args.until is not None:
        try:
            groups = [group.until(args.until) for group in groups]
        except ValueError as error:
            return fail(str(error))
    if args.by:
        try:
            groups, pool_notes = compare.regroup(groups, args.by)
        except ValueError as error:
            return fail(f"--by {' '.join(args.by)}: {error}")
        notes += pool_notes
    for note in notes:
        print(f"note: {note}")
    allowed = [g.label for g in groups] + sorted({g.method for g in groups} - {""})
    if args.against is not None and args.against not in allowed:
        return fail(
            f"--against {args.against!r} is not allowed: expected a group, one of "
            f"{[g.label for g in groups]}, or a method (each group against that method's group "
            f"of the same parameters), one of {sorted({g.method for g in groups})}"
        )
    if not groups:
        return fail(f"no finished run under {', '.join(map(str, args.dirs))} has seeds to compare")
    try:
        compare.check_finite(groups)
        if args.threshold is None:
            args.threshold = compare.default_threshold(groups)
    except ValueError as error:
        return fail(str(error))
    # each group with per-step values, and its last step
    ends = {
        g.label: int(g.steps[-1]) for g in groups if g.steps is not None and g.curves is not None
    }
    asked = args.steps is not None  # a step asked for past a run's end is an error
    args.steps = args.steps if asked else [point(s) for s in DEFAULT_STEPS]
    for step in [s for s in args.steps if isinstance(s, int)]:
        short = [g for g in groups if g.label in ends and step > ends[g.label]]
        if not short:
            continue
        where = ", ".join(f"{g.label} ({g.runs[0]}: {ends[g.label]} steps)" for g in short)
        if asked:
            return fail(
                f"--steps {step} is past the end of {where}; ask for steps within every run, "
                "or 'final'"
            )
        print(f"note: step {step} is past the end of {where}: left out")
        args.steps.remove(step)
    print(
        f"comparing {len(groups)} group(s): "
        + ", ".join(f"{g.label} ({len(g.seeds)} seeds)" for g in groups)
    )
    against, shown = args.against, groups
    ranked_groups = [g for g in groups if "final" in g.finals]
    ranked = against is None and len(ranked_groups) > compare.RANKED_AFTER
    if ranked:
        order = sorted(ranked_groups, key=lambda g: float(np.mean(g.finals["final"])))
        against = order[0].label
        n = len(ranked_groups)
        print(
            f"note: {n} groups: each is compared with the best by mean final {args.metric}, "
            f"{against}, not in all {n * (n - 1) // 2} pairs (the ranking: stats.md, "
            f"ranked.csv, ranked.png; curves and paired differences of the "
            f"{compare.RANKED_AFTER} best); --against chooses another baseline"
        )
        # the best, and every group that has no final value to rank by (robot play runs)
        shown = order[: compare.RANKED_AFTER] + [g for g in groups if "final" not in g.finals]
        if "final" not in args.steps:
            args.steps.append("final")
    for note in compare.pairing_notes([g for g in groups if g.finals], against):
        print(f"note: {note}")

    runs = dict.fromkeys(run for group in groups for run in group.runs)  # verified by read_groups
    markers = {str(run): store.read_marker(run)[1] or {} for run in runs}
    if code := check_code(markers, args.strict):
        return code

    out = args.out or Path("results/compare") / datetime.datetime.now().strftime(
        "%Y-%m-%d_%H-%M-%S"
    )
    inputs = sorted(
        {
            (str(run), hashlib.sha256((run / store.DONE).read_bytes()).hexdigest())
            for group in groups
            for run in group.runs
        }
    )
    options = {
        k: (str(v) if isinstance(v, Path) else v)
        for k, v in vars(args).items()
        if k not in ("dirs", "out", "strict")  # --strict changes no output
    }
    ident = store.identity("compare", {"inputs": [list(i) for i in inputs], **options})
    try:
        writer = store.begin(out, ident, advice="--out ANOTHER_DIR")
    except (store.RunRefusedError, store.CorruptRunError) as error:
        return fail(str(error))
    if writer is None:
        print(f"{out} already holds this comparison:\n")
        print((out / "stats.md").read_text())
        return 0

    kw = {"resamples": args.resamples, "seed": args.seed}
    points = [*args.steps, "auc"]
    final_steps = {int(g.steps[-1]) for g in groups if g.steps is not None and g.curves is not None}
    points = [
        p for p in points if not (isinstance(p, int) and p in final_steps and "final" in points)
    ]
    table = compare.statistics(groups, points, args.threshold, against=against, **kw)
    curves = [g for g in shown if g.curves is not None]
    paired = compare.paired_curves(shown, against=against, **kw)
    text = compare.markdown(table, args.metric, args.threshold)
    ranks = compare.ranking(table, against) if ranked else None
    if ranks is not None:
        text = compare.ranked_markdown(ranks, args.metric) + "\n" + text
    if not paired.empty:
        lines = [
            compare.crossover(rows) for _, rows in paired.groupby(["group", "baseline"], sort=False)
        ]
        text += (
            f"\n### {args.metric}: who overtakes whom (95% bootstrap band of the difference)\n\n"
        )
        text += "".join(f"- {line}\n" for line in lines)
    outputs = {
        "stats.csv": lambda tmp: table.to_csv(tmp, index=False),
        "stats.md": lambda tmp: tmp.write_text(text),
    }
    figures = {}
    if ranks is not None:
        outputs["ranked.csv"] = lambda tmp: ranks.to_csv(tmp, index=False)
        figures["ranked.png"] = plots.ranked_intervals(ranks, args.metric)
    if curves:
        bands = pd.concat([compare.curve_bands(g, **kw) for g in curves], ignore_index=True)
        outputs["curves.csv"] = lambda tmp: bands.to_csv(tmp, index=False)
        figures["curves.png"] = plots.compare_curves(bands, args.metric)
    if not paired.empty:
        outputs["paired.csv"] = lambda tmp: paired.to_csv(tmp, index=False)
        figures["paired.png"] = plots.paired_differences(paired, args.metric)
    with_values = [g for g in shown if g.finals]
    if with_values:
        profile_values = {}
        for p in points:
            present = [(g, v) for g in with_values if (v := g.at(p)) is not None]
            if not present:
                continue
            pooled = np.concatenate([v for _, v in present])
            taus = np.linspace(pooled.min(), pooled.max(), 101)
            profile_values[compare.point_name(p)] = {
                g.label: pd.DataFrame(
                    {"tau": taus, **stats.profile(v, taus, **kw)._asdict()}
                ).rename(columns={"point": "mean"})
                for g, v in present
            }
        figures["profiles.png"] = plots.profiles(profile_values, args.metric)
    staged = [g for g in shown if g.states is not None]
    if staged:
        stage_frames = []
        for g in staged:
            stage_frames.append(compare.stage_bands(g, args.window, **kw))
        stages = pd.concat(stage_frames, ignore_index=True)
        outputs["stages.csv"] = lambda tmp: stages.to_csv(tmp, index=False)
        figure = plots.stage_bands(stages)
        for ax, g in zip(figure.axes, staged, strict=False):
            ax.set_title(f"{g.label} ({len(g.seeds)} seeds)", fontsize="small")
        figures["stages.png"] = figure
    for name, write in outputs.items():
        writer.write(name, write)
    for name, figure in figures.items():
        plots.save_png(figure, writer.path(name))
    writer.finish()
    print()
    print(text)
    print(f"wrote {', '.join(sorted([*outputs, *figures]))} into {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
