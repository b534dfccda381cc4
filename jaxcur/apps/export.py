"""Exports finished runs to TensorBoard: curves as scalars, parameters and finals as HParams.

    jaxcur-export DIR ... --tensorboard OUT
    tensorboard --logdir OUT

Reads the finished runs at or under each DIR (fig5 runs and vectorized sweeps with curves;
other kinds and unfinished runs are skipped with a note; a finished run whose files do not
match its manifest stops it with exit 2, naming the file) and writes one TensorBoard run per
method of a fig5 run, or per method and grid point of a sweep, at OUT/<run>/<method>:

- scalars per step from the run's curves.csv: `distance/mean`, `distance/lo`, `distance/hi`,
  and the same for `margin_error` (mean over seeds and 95% interval);
- `final/distance`, `final/margin_error`, `auc/distance` at the last step (means over seeds);
- through TensorBoard's HParams plugin, the run's parameters: `method` and every config key
  whose value differs between the exported runs (resolved: defaults included, a null spelled
  `null`), with the finals as its metrics; OUT itself gets the experiment's summary (each
  parameter's values, the metrics), so TensorBoard's HPARAMS tab shows the study as a table,
  parallel coordinates and a scatter plot.

The export is written into a temporary folder beside OUT and renamed onto it at the end;
an OUT that exists is refused (exit 2), so an export is never mixed with another. Needs the
`track` extra (`pip install 'jaxcur[track]'`: TensorBoard, without TensorFlow).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from jaxcur.apps.cli import argument_parser, fail, require_dirs

PROG = "jaxcur-export"
KINDS = ("fig5", "sweep")  # run kinds with curves
METRICS = ("final/distance", "final/margin_error", "auc/distance")  # the HParams metrics


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argument_parser(PROG, __doc__)
    parser.add_argument("dirs", type=Path, nargs="+", help="run directories, or roots of runs")
    parser.add_argument(
        "--tensorboard", type=Path, required=True, metavar="OUT", help="the logdir to write"
    )
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if code := require_dirs(args.dirs):
        return code
    out: Path = args.tensorboard
    if out.exists():
        return fail(
            f"{out} exists: an export goes into a new directory (remove it, or name another)"
        )
    try:
        from tensorboard.compat.proto import event_pb2  # noqa: F401
    except ImportError:
        return fail("jaxcur-export needs TensorBoard: pip install 'jaxcur[track]'")
    from jaxcur.io import store

    try:
        trials, notes = collect(args.dirs)
    except (store.CorruptRunError, ValueError, OSError) as error:
        return fail(str(error))
    for note in notes:
        print(f"note: {note}")
    if not trials:
        return fail(
            f"no finished fig5 or sweep run with curves under {', '.join(map(str, args.dirs))}"
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        keys = write(staging, trials)
        staging.rename(out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    print(f"exported {len(trials)} TensorBoard run(s), parameters {['method', *keys]}, into {out}")
    print(f"view them with: tensorboard --logdir {out}")
    return 0


def collect(dirs: Iterable[Path]) -> tuple[list[dict[str, Any]], list[str]]:
    """The trials to export: one per method of each finished fig5 run, and per method and
    grid point of each finished sweep with curves, as {name, params, curves}."""
    import pandas as pd

    from jaxcur.analysis.compare import find_runs
    from jaxcur.analysis.runs import flatten, spell

    found, notes = find_runs(dirs)
    roots = [Path(d) for d in dirs]
    trials = []
    for run_dir, marker in found:
        if marker["kind"] not in KINDS:
            notes.append(f"skipped {run_dir}: a {marker['kind']} run has no curves to export")
            continue
        if not (run_dir / "curves.csv").exists():
            notes.append(f"skipped {run_dir}: it has no curves.csv (a sweep older than its curves)")
            continue
        config = {k: v for k, v in flatten(marker["config"]).items() if not k.startswith("grid.")}
        curves = pd.read_csv(run_dir / "curves.csv")
        base = name_of(run_dir, roots)
        if marker["kind"] == "fig5":
            for method, rows in curves.groupby("method", sort=False):
                params = config | {"method": str(method)}
                trials.append({"name": f"{base}/{method}", "params": params, "curves": rows})
            continue
        points = ["alpha", "gamma", "transition_lr"]
        keyed = curves.assign(
            **{k: curves[k].astype(object).where(curves[k].notna(), None) for k in points}
        )
        for values, rows in keyed.groupby(["method", *points], sort=False, dropna=False):
            method, *point = values
            named = {
                f"agent.{k}": None if pd.isna(v) else float(v)
                for k, v in zip(points, point, strict=True)
            }
            label = ",".join(f"{k.removeprefix('agent.')}={spell(v)}" for k, v in named.items())
            params = config | named | {"method": str(method)}
            trials.append({"name": f"{base}/{label}/{method}", "params": params, "curves": rows})
    return trials, notes


def name_of(run_dir: Path, roots: list[Path]) -> str:
    """A run's name: its path under the DIR it was found in, with that DIR's own name first."""
    for root in roots:
        try:
            rest = run_dir.resolve().relative_to(root.resolve())
        except ValueError:
            continue
        return (Path(root.resolve().name) / rest).as_posix()
    return run_dir.name


def hparam_values(trials: list[dict[str, Any]]) -> tuple[list[str], list[dict[str, Any]]]:
    """The keys that tell the trials apart (with `method`) and each trial's values, numbers
    where every trial's value is a number, else as the config spells them."""
    from jaxcur.analysis.frames import UNSWEPT
    from jaxcur.analysis.runs import differing_keys, spell

    configs = [trial["params"] for trial in trials]
    varying = sorted(differing_keys(configs, skip=(*UNSWEPT, "method")))

    def number(value: Any) -> bool:
        return isinstance(value, (int, float)) and not isinstance(value, bool)

    numeric = {key for key in varying if all(number(c.get(key)) for c in configs)}
    values = []
    for config in configs:
        row: dict[str, Any] = {"method": config["method"]}
        for key in varying:
            value = config.get(key)
            row[key] = float(value) if key in numeric else spell(value)
        values.append(row)
    return varying, values


def write(out: Path, trials: list[dict[str, Any]]) -> list[str]:
    """Writes the trials' event files under `out`; returns the parameters besides `method`."""
    import numpy as np
    from tensorboard.compat.proto import event_pb2, summary_pb2
    from tensorboard.plugins.hparams import summary_v2 as hp
    from tensorboard.summary.writer.event_file_writer import EventFileWriter

    keys, values = hparam_values(trials)
    now = time.time()

    def scalar(tag: str, value: float) -> Any:
        return summary_pb2.Summary(value=[summary_pb2.Summary.Value(tag=tag, simple_value=value)])

    for trial, params in zip(trials, values, strict=True):
        writer = EventFileWriter(str(out / trial["name"]))
        rows = trial["curves"].sort_values("step")
        for row in rows.itertuples():
            for metric in ("distance", "margin_error"):
                for part in ("mean", "lo", "hi"):
                    value = float(getattr(row, f"{metric}_{part}"))
                    if np.isfinite(value):
                        event = event_pb2.Event(
                            wall_time=now,
                            step=int(row.step),
                            summary=scalar(f"{metric}/{part}", value),
                        )
                        writer.add_event(event)
        last = rows.iloc[-1]
        steps, means = rows["step"].to_numpy(), rows["distance_mean"].to_numpy(np.float64)
        ok = steps >= 1
        finals = {
            "final/distance": float(last["distance_mean"]),
            "final/margin_error": float(last["margin_error_mean"]),
            "auc/distance": float(np.trapezoid(means[ok], steps[ok])),
        }
        for tag, value in finals.items():
            writer.add_event(
                event_pb2.Event(wall_time=now, step=int(last["step"]), summary=scalar(tag, value))
            )
        summary = hp.hparams_pb(params, trial_id=trial["name"], start_time_secs=now)
        writer.add_event(event_pb2.Event(wall_time=now, summary=summary))
        writer.close()
    domains = {}
    for key in ["method", *keys]:
        seen = {v[key] for v in values}
        domains[key] = (
            sorted(seen) if all(isinstance(v, float) for v in seen) else sorted(seen, key=str)
        )
    config = hp.hparams_config_pb(
        [hp.HParam(key, hp.Discrete(domain)) for key, domain in domains.items()],
        [hp.Metric(tag, display_name=tag) for tag in METRICS],
        time_created_secs=now,
    )
    writer = EventFileWriter(str(out))
    writer.add_event(event_pb2.Event(wall_time=now, summary=config))
    writer.close()
    return keys


if __name__ == "__main__":
    sys.exit(main())
