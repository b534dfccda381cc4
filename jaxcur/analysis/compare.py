"""Comparisons over seeds of finished runs of any kind (jaxcur-compare).

`read_groups` turns finished runs into *groups*: one method of a fig5 run (curves over
steps), one method at one grid point of a vectorized sweep (final values and areas only), or
the robot play runs of one config (one seed a run: the heights placed upon). `statistics`
computes, with `jaxcur.analysis.stats`, rliable's aggregates per group and point, the paired
differences and probabilities of improvement between groups, and the steps to a threshold.

Seeds of two groups are *paired* when they share their true models: same world, dtype and
base seed (seed i is `fold_in(key(seed), i)`, so seed i draws the same true model in every
method and every run of that world). Otherwise they are compared unpaired.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from jaxcur.analysis import frames, stats, sweep_tables
from jaxcur.analysis.runs import differing_keys as differing_keys_of
from jaxcur.analysis.runs import flatten, spell
from jaxcur.core import constants
from jaxcur.core.params import LATER_KEYS
from jaxcur.io import files, store

KINDS = ("fig5", "sweep", "play")  # run kinds with per-seed results
SKIPPED = {
    "bench": "a benchmark run holds throughputs, not seeds' results",
    "perception_eval": "a perception evaluation holds detection errors, not seeds' results",
    "compare": "a comparison holds statistics, not seeds' results",
}
PLAY_HEIGHTS = 3  # the robot places upon heights 0..2 (max tower height 3, SPEC §4)
PLAY_SHOWN_ONLY = ("seed", "interactions", "resume", "video", "frames", "progress", "retries")
# what a play run's identity leaves out at its default (`rigs.recorded`): groups are named by it
PLAY_DEFAULTS = {"robot.arm": "ideal"}


@dataclasses.dataclass
class Group:
    """The seeds of one method under one config.

    Attributes:
      label: how tables and figures name it.
      kind: the run kind it was read from (fig5, sweep, play).
      key: the pairing key (world, dtype, base seed); None: pairs with nothing.
      seeds: [n] the seed indices.
      steps: [T] the steps of `curves` and `states` (None: no per-step values).
      curves: [n, T] the metric per seed and step, or None.
      finals: {"final": [n], "auc": [n]} the last step's value and the area under the curve.
      states: [n, T] the height placed upon at each step, or None.
      n_blocks: placement heights 0..n_blocks-1.
      runs: the run directories it was read from.
      method: its method (signal).
      params: its run's resolved config, flattened ('agent.alpha': 1.0), a grid point's
        values included; what its label names of it (`label_by_parameters`).
    """

    label: str
    kind: str
    key: str | None
    seeds: np.ndarray
    steps: np.ndarray | None
    curves: np.ndarray | None
    finals: dict[str, np.ndarray]
    states: np.ndarray | None
    n_blocks: int
    runs: list[Path]
    method: str = ""
    params: dict[str, Any] = dataclasses.field(default_factory=dict)

    def until(self, step: int) -> Group:
        """The group cut to its steps <= `step` ("final" and "auc" then end there too); a
        group without per-step values is returned as it is."""
        if self.steps is None:
            return self
        keep = self.steps <= step
        if not keep.any():
            raise ValueError(f"{self.label} has no step <= {step} (its first is {self.steps[0]})")
        steps = self.steps[keep]
        curves = None if self.curves is None else self.curves[:, keep]
        finals = {} if curves is None else {"final": curves[:, -1], "auc": stats.auc(curves, steps)}
        states = None if self.states is None else self.states[:, keep]
        return dataclasses.replace(self, steps=steps, curves=curves, finals=finals, states=states)

    def at(self, point: int | str) -> np.ndarray | None:
        """[n] values at a step (an int), "final" or "auc"; None if the group lacks it."""
        if isinstance(point, str):
            return self.finals.get(point)
        if self.steps is None or self.curves is None or point not in set(self.steps.tolist()):
            return None
        return self.curves[:, int(np.searchsorted(self.steps, point))]


def open_run(run_dir: Path, reads: str) -> dict:
    """The verified DONE.json of a finished run; raises CorruptRunError saying that `reads`
    reads finished runs only (the glue every reader of a run shares)."""
    try:
        return store.verify(run_dir)
    except store.CorruptRunError as error:
        raise store.CorruptRunError(f"{error}; {reads} reads finished runs only") from error


def find_runs(dirs: Iterable[Path]) -> tuple[list[tuple[Path, dict]], list[str]]:
    """The finished runs at or under each of `dirs`, verified, as (directory, DONE.json), and
    notes on what was skipped (unfinished runs; run kinds without seeds' results).

    Raises:
      FileNotFoundError: a directory does not exist.
      store.CorruptRunError: a finished run's files do not match its manifest.
    """
    found, notes, seen = [], [], set()
    for root in dirs:
        root = Path(root)
        if not root.is_dir():
            raise FileNotFoundError(f"{root} does not exist or is not a directory")
        finished, unfinished = store.finished_runs(root)
        notes += [f"skipped unfinished run {path} (no {store.DONE})" for path in unfinished]
        for run_dir in finished:
            if run_dir.resolve() in seen:
                continue
            seen.add(run_dir.resolve())
            marker = open_run(run_dir, "jaxcur-compare")
            if marker["kind"] in KINDS:
                found.append((run_dir, marker))
            else:
                why = SKIPPED.get(marker["kind"], "no seeds' results")
                notes.append(f"skipped {run_dir}: {why}")
    return found, notes


def pairing_key(config: dict[str, Any]) -> str:
    """Seeds of runs with one key share their true models (world, dtype, base seed)."""
    keys = {"world": config.get("world"), "dtype": config.get("dtype"), "seed": config.get("seed")}
    return json.dumps(keys, sort_keys=True, default=str)


def placement_heights(config: dict[str, Any]) -> int:
    """H, the placement heights 0..H-1 of a run's world: world.max_height, else n_blocks."""
    world = config["world"]
    return int(world.get("max_height") or world["n_blocks"])


def _by_seed(rows: pd.DataFrame, column: str, n: int, t: int) -> np.ndarray:
    values = rows[column].to_numpy()
    if values.size != n * t:
        raise ValueError(f"{column}: {values.size} rows, not {n} seeds x {t} steps")
    return values.reshape(n, t)


def _fig5_groups(run_dir: Path, marker: dict, metric: str) -> list[Group]:
    config = marker["config"]
    columns = [*frames.ROW_KEYS, metric, "state"]
    metrics = frames.read_table(run_dir / "metrics.parquet", columns=columns)
    groups = []
    # the method column is categorical: compared as it is (as strings it takes a second)
    for method in config.get("methods") or [str(m) for m in pd.unique(metrics["method"])]:
        rows = metrics[metrics["method"] == method]
        if rows.empty:
            raise ValueError(f"{run_dir / 'metrics.parquet'} has no rows of method {method!r}")
        seeds, steps = np.unique(rows["seed"]), np.unique(rows["step"])
        curves = _by_seed(rows, metric, len(seeds), len(steps)).astype(np.float64)
        groups.append(
            Group(
                label=method,
                kind="fig5",
                key=pairing_key(config),
                seeds=seeds,
                steps=steps,
                curves=curves,
                finals={"final": curves[:, -1], "auc": stats.auc(curves, steps)},
                states=_by_seed(rows, "state", len(seeds), len(steps)),
                n_blocks=placement_heights(config),
                runs=[run_dir],
                method=str(method),
                params=with_later_keys(flatten(config)),
            )
        )
    return groups


def with_later_keys(params: dict[str, Any]) -> dict[str, Any]:
    """A run's flattened config with the keys added after it was recorded at the values it
    ran with (`params.LATER_KEYS`; its identity leaves them out there), so its group is named
    `world.floor_actions=6` rather than `=null` beside a run that sets the key."""
    return {**LATER_KEYS, **params}


def _sweep_groups(run_dir: Path, marker: dict, metric: str) -> list[Group]:
    config = marker["config"]
    groups = []
    base = {k: v for k, v in with_later_keys(flatten(config)).items() if not k.startswith("grid.")}
    for label, point, rows in sweep_tables.sweep_points(run_dir):
        for method, frame in rows.groupby("method", sort=False):
            frame = frame.sort_values("seed")
            groups.append(
                Group(
                    label=f"{method} [{label}]",
                    kind="sweep",
                    key=pairing_key(config),
                    seeds=frame["seed"].to_numpy(),
                    steps=None,
                    curves=None,
                    finals={
                        "final": frame[f"final_{metric}"].to_numpy(np.float64),
                        "auc": frame[f"{metric}_auc"].to_numpy(np.float64),
                    },
                    states=None,
                    n_blocks=placement_heights(config),
                    runs=[run_dir],
                    method=str(method),
                    params=base | point,
                )
            )
    return groups


def _play_groups(play: list[tuple[Path, dict]]) -> tuple[list[Group], list[str]]:
    """Play runs of one config (but for the seed and length) form one group, a seed a run."""
    by_config: dict[str, list[tuple[Path, dict]]] = {}
    for run_dir, marker in play:
        config = {k: v for k, v in marker["config"].items() if k not in PLAY_SHOWN_ONLY}
        by_config.setdefault(json.dumps(config, sort_keys=True, default=str), []).append(
            (run_dir, marker)
        )
    configs = [PLAY_DEFAULTS | flatten(json.loads(key)) for key in by_config]
    named = differing_keys_of(configs) if len(configs) > 1 else []
    groups, notes = [], []
    for index, runs in enumerate(by_config.values()):
        logs = [files.read_parquet(d / "interactions.parquet", ["step", "state"]) for d, _ in runs]
        # one seed counts once: of runs of one config and seed, the longest is kept
        kept: dict[int, int] = {}
        for i, (_, marker) in enumerate(runs):
            seed = int(marker["config"].get("seed", 0))
            if seed in kept:
                longer, shorter = sorted((kept[seed], i), key=lambda j: -len(logs[j]))
                notes.append(
                    f"play runs {runs[longer][0]} and {runs[shorter][0]} have one config and "
                    f"seed {seed}; only {runs[longer][0]} counts"
                )
                kept[seed] = longer
            else:
                kept[seed] = i
        order = sorted(kept.values())
        runs, logs = [runs[i] for i in order], [logs[i] for i in order]
        length = min(len(log) for log in logs)
        if length == 0:
            notes.append(f"skipped play runs {[str(d) for d, _ in runs]}: a log has no rows")
            continue
        if any(len(log) != length for log in logs):
            notes.append(f"play runs cut to their shortest log, {length} interactions")
        method = str(runs[0][1]["config"].get("method", "curiosity"))
        shown = " ".join(f"{k}={spell(configs[index].get(k))}" for k in named)
        label = f"robot {method}" + (f" [{shown}]" if shown else "")
        seeds = np.asarray([int(m["config"].get("seed", i)) for i, (_, m) in enumerate(runs)])
        states = np.stack([log["state"].to_numpy()[:length] for log in logs])
        groups.append(
            Group(
                label=label,
                kind="play",
                key=None,
                seeds=seeds,
                steps=logs[0]["step"].to_numpy()[:length],  # interactions, from 0
                curves=None,
                finals={},
                states=states,
                n_blocks=PLAY_HEIGHTS,
                runs=[d for d, _ in runs],
                method=method,
            )
        )
    return groups, notes


def read_groups(dirs: Iterable[Path], metric: str = "distance") -> tuple[list[Group], list[str]]:
    """The groups of every finished run at or under `dirs` (see the module docstring), and
    notes on what was skipped. Labels are made unique by adding the run's directory.

    Raises:
      FileNotFoundError, store.CorruptRunError: as `find_runs`.
      ValueError: a finished run's tables cannot be read, naming the run.
    """
    if metric not in constants.CURVE_METRICS:
        raise ValueError(
            f"metric={metric!r} is not allowed: expected one of {constants.CURVE_METRICS}"
        )
    found, notes = find_runs(dirs)
    groups: list[Group] = []
    for run_dir, marker in found:
        try:
            if marker["kind"] == "fig5":
                groups += _fig5_groups(run_dir, marker, metric)
            elif marker["kind"] == "sweep":
                groups += _sweep_groups(run_dir, marker, metric)
        except (OSError, ValueError, KeyError) as error:
            raise ValueError(f"cannot read the finished run {run_dir}: {error}") from error
    play = [(run_dir, marker) for run_dir, marker in found if marker["kind"] == "play"]
    try:
        play_groups, play_notes = _play_groups(play)
    except (OSError, ValueError, KeyError) as error:
        raise ValueError(
            f"cannot read the play runs {[str(d) for d, _ in play]}: {error}"
        ) from error
    groups += play_groups
    notes += play_notes
    label_by_parameters([g for g in groups if g.kind != "play"])
    counts = pd.Series([group.label for group in groups]).value_counts()
    for group in groups:
        if counts.get(group.label, 0) > 1 and group.kind != "play":
            group.label = f"{group.label} @ {group.runs[0]}"
    return groups, notes


SHAPING = ("world.n_blocks", "world.max_height", "steps", "dtype")  # never pooled over


def regroup(groups: list[Group], by: list[str]) -> tuple[list[Group], list[str]]:
    """Groups formed by method and the values of the config keys `by` (`--by`): the fig5 and
    sweep groups that agree on them are pooled, their seeds together (replicate runs of other
    base seeds, say); play groups are kept as they are. Returns the groups, labelled
    'method [key=value ...]', and notes on what was pooled.

    Raises:
      ValueError: a key no group has; pooled groups that differ in what shapes the metric
        (world, steps, dtype) or in their steps; or that share seeds (the same base seed and
        seed ids: a seed would count twice), naming them.
    """
    known = {key for group in groups for key in group.params}
    if missing := [key for key in by if key not in known and key != "method"]:
        raise ValueError(f"--by {missing} is not allowed: expected config keys, of {sorted(known)}")
    keys = [key for key in by if key != "method"]
    buckets: dict[tuple, list[Group]] = {}
    for group in groups:
        if group.kind != "play":
            values = tuple(spell(group.params.get(key)) for key in keys)
            buckets.setdefault((group.method, values), []).append(group)
    pooled, notes = [], []
    for (method, values), members in buckets.items():
        named = " ".join(f"{k}={v}" for k, v in zip(keys, values, strict=True))
        label = f"{method} [{named}]" if keys else method
        check_poolable(label, members)
        pooled.append(pool(label, members))
        if len(members) > 1:
            runs = [str(run) for member in members for run in member.runs]
            n_seeds = sum(len(member.seeds) for member in members)
            notes.append(f"{label}: {len(members)} groups pooled, {n_seeds} seeds, of {runs}")
    return pooled + [g for g in groups if g.kind == "play"], notes


def check_poolable(label: str, members: list[Group]) -> None:
    """Raises ValueError where `members` cannot be one group (see `regroup`)."""
    for key in SHAPING:
        seen = {spell(member.params.get(key)) for member in members}
        if len(seen) > 1:
            raise ValueError(f"{label} would pool runs of {key} = {sorted(seen)}: add it to --by")
    steps = [member.steps for member in members if member.steps is not None]
    if any(not np.array_equal(other, steps[0]) for other in steps[1:]):
        raise ValueError(f"{label} would pool runs of different steps")
    taken: dict[str, set[int]] = {}
    for member in members:
        if member.key is None:
            continue
        seeds = set(member.seeds.tolist())
        if taken.setdefault(member.key, set()) & seeds:
            runs = [str(run) for m in members for run in m.runs]
            raise ValueError(
                f"{label} would pool runs that share seeds (one base seed and world: {runs}): "
                "a seed would count twice"
            )
        taken[member.key] |= seeds


def pool(label: str, members: list[Group]) -> Group:
    """One group of `members`' seeds (checked by `check_poolable`), labelled `label`."""
    first = members[0]
    if len(members) == 1:
        return dataclasses.replace(first, label=label)

    def stacked(name: str) -> np.ndarray | None:
        parts = [getattr(member, name) for member in members]
        return None if parts[0] is None else np.concatenate(parts)

    same = {
        key: value
        for key, value in first.params.items()
        if all(spell(m.params.get(key)) == spell(value) for m in members)
    }
    pairing = {member.key for member in members}
    return dataclasses.replace(
        first,
        label=label,
        key=pairing.pop() if len(pairing) == 1 else None,
        seeds=np.concatenate([member.seeds for member in members]),
        curves=stacked("curves"),
        states=stacked("states"),
        finals={p: np.concatenate([m.finals[p] for m in members]) for p in first.finals},
        runs=[run for member in members for run in member.runs],
        params=same,
    )


# config keys that name no difference between groups' results (how a run is run or shown)
UNLABELLED = (*frames.UNSWEPT, "methods")


def differing_keys(groups: list[Group]) -> list[str]:
    """The config keys whose value (as the config spells it) is not the same in all `groups`,
    sorted; keys that change no method's rows (`UNLABELLED`) left out."""
    return sorted(differing_keys_of([group.params for group in groups], skip=UNLABELLED))


def label_by_parameters(groups: list[Group]) -> None:
    """Labels each group by its method and the parameters that differ between the groups
    ('curiosity [agent.alpha=0.5 agent.gamma=0.9]'); the method alone where none differ."""
    keys = differing_keys(groups)
    for group in groups:
        named = [f"{key}={spell(group.params.get(key))}" for key in keys]
        group.label = f"{group.method} [{' '.join(named)}]" if named else group.method


def pairs(groups: list[Group], against: str | None = None) -> list[tuple[Group, Group]]:
    """The (group, baseline) pairs compared: every pair, later minus earlier (the methods'
    order in the run), or each group minus the one labelled `against`.

    Raises:
      ValueError: no group is labelled `against`.
    """
    if against is None:
        return [(second, first) for first, second in itertools.combinations(groups, 2)]
    labels = [group.label for group in groups]
    if against in labels:
        baseline = groups[labels.index(against)]
        return [(group, baseline) for group in groups if group is not baseline]
    methods = {group.method for group in groups}
    if against not in methods:
        raise ValueError(
            f"--against {against!r} is not allowed: expected one of {labels} or a method, "
            f"one of {sorted(methods)}"
        )
    # a method: each group against that method's group of the same parameters (grid point)
    keys = differing_keys(groups)

    def point(group: Group) -> str:
        return json.dumps({k: spell(group.params.get(k)) for k in keys}, sort_keys=True)

    baselines = {point(g): g for g in groups if g.method == against}
    return [
        (group, baselines[point(group)])
        for group in groups
        if group.method != against and point(group) in baselines
    ]


def matched(a: Group, b: Group) -> tuple[np.ndarray, np.ndarray] | None:
    """The rows of `a` and of `b` whose seeds share their true model (same key: world, dtype
    and base seed; same seed id), in seed order; None where they share none. A 100-seed and
    a 200-seed run of one base seed share seeds 0..99."""
    if a.key is None or a.key != b.key:
        return None
    common, rows_a, rows_b = np.intersect1d(a.seeds, b.seeds, return_indices=True)
    return (rows_a, rows_b) if len(common) else None


def paired(a: Group, b: Group) -> bool:
    """Whether some seeds of `a` and `b` share their true model (`matched`): their
    differences are then taken over those seeds, paired."""
    return matched(a, b) is not None


def pair_values(a: Group, b: Group, x: np.ndarray, y: np.ndarray) -> tuple:
    """(x, y, paired) for a difference of `a` minus `b`: the matched seeds' rows of x and y
    (seeds first) where they share true models, else all of both, unpaired."""
    rows = matched(a, b)
    if rows is None:
        return x, y, False
    return x[rows[0]], y[rows[1]], True


def pairing_notes(groups: list[Group], against: str | None = None) -> list[str]:
    """A line for each compared pair that is paired on only some of its seeds."""
    notes = []
    for group, baseline in pairs(groups, against):
        rows = matched(group, baseline)
        if rows is None or len(rows[0]) == len(group.seeds) == len(baseline.seeds):
            continue
        notes.append(
            f"{group.label} − {baseline.label}: paired on their {len(rows[0])} common seeds "
            f"({group.label} has {len(group.seeds)}, {baseline.label} {len(baseline.seeds)}); "
            "the others are left out of the differences"
        )
    return notes


def check_finite(groups: list[Group]) -> None:
    """Refuses a group holding a value that cannot be right.

    Raises:
      ValueError: naming the group (method), its run, the seed and the step of the first
        non-finite value.
    """
    for group in groups:
        if group.curves is None:  # finals only (a sweep's grid points)
            for point, values in group.finals.items():
                if len(bad_seeds := group.seeds[~np.isfinite(values)]):
                    raise ValueError(
                        f"{group.label}: a non-finite {point_name(point)} value in run "
                        f"{group.runs[0]}, seed {bad_seeds[0]}: nothing was compared"
                    )
            continue
        bad = np.argwhere(~np.isfinite(group.curves))
        if len(bad):
            row, column = bad[0]
            run = group.runs[row] if len(group.runs) == len(group.seeds) else group.runs[0]
            assert group.steps is not None  # a group with curves has their steps
            raise ValueError(
                f"{group.label}: a non-finite value ({group.curves[row, column]}) in run {run}, "
                f"seed {group.seeds[row]}, step {group.steps[column]}; "
                f"{len(bad)} value(s) of the group are not finite: nothing was compared"
            )


def default_threshold(groups: list[Group]) -> float:
    """The default `--threshold`: one per placement height, H (8 at the paper's N = 8), so it
    scales with the world (the distance starts near 7H/3).

    Raises:
      ValueError: the groups with curves have different H, naming them: give --threshold.
    """
    heights = {group.n_blocks for group in groups if group.curves is not None}
    if len(heights) > 1:
        raise ValueError(
            f"the runs have {sorted(heights)} placement heights: steps to reach one threshold "
            "need it given (--threshold)"
        )
    return float(heights.pop()) if heights else 8.0


def point_name(point: int | str) -> str:
    return f"step {point}" if isinstance(point, int) else {"auc": "AUC"}.get(point, point)


def statistics(
    groups: list[Group],
    points: list[int | str],
    threshold: float,
    resamples: int = stats.RESAMPLES,
    seed: int = 0,
    against: str | None = None,
) -> pd.DataFrame:
    """The comparison's long table (stats.csv): one row per statistic (pairs: `pairs`).

    Columns: table (aggregate | difference | improvement | steps_to_reach | reached), group,
    baseline (the other group of a pair, else ""), point, statistic, value, lo, hi, n_seeds,
    paired. Differences are `group - baseline` (negative: group lower, ahead); improvement
    is P(group < baseline). Steps to reach the threshold: their median (a seed that never
    reaches it counts as steps + 1) and the share of seeds that reach it.
    """
    rows: list[dict[str, Any]] = []

    def add(table, group, baseline, point, statistic, interval, n, is_paired) -> None:
        rows.append(
            {
                "table": table,
                "group": group,
                "baseline": baseline,
                "point": point_name(point),
                "statistic": statistic,
                "value": float(interval.point),
                "lo": float(interval.lo),
                "hi": float(interval.hi),
                "n_seeds": int(n),
                "paired": is_paired,
            }
        )

    with_values = [g for g in groups if g.finals]
    for group in with_values:
        for point in points:
            values = group.at(point)
            if values is None:
                continue
            for name, function in stats.STATISTICS.items():
                interval = stats.bootstrap([values], function, resamples=resamples, seed=seed)
                add("aggregate", group.label, "", point, name, interval, len(values), False)
    for group, baseline in pairs(with_values, against):
        for point in points:
            x, y = group.at(point), baseline.at(point)
            if x is None or y is None:
                continue
            x, y, is_paired = pair_values(group, baseline, x, y)
            kw: dict[str, Any] = {"paired": is_paired, "resamples": resamples, "seed": seed}
            for name in stats.STATISTICS:
                interval = stats.difference(x, y, name, **kw)
                add(
                    "difference",
                    group.label,
                    baseline.label,
                    point,
                    name,
                    interval,
                    len(x),
                    is_paired,
                )
            interval = stats.probability_of_improvement(x, y, **kw)
            add(
                "improvement",
                group.label,
                baseline.label,
                point,
                "P(lower)",
                interval,
                len(x),
                is_paired,
            )
    for group in with_values:
        if group.curves is None:
            continue
        assert group.steps is not None  # a group with curves has their steps
        reach = stats.steps_to_reach(group.curves, group.steps, threshold).astype(np.float64)
        median = stats.bootstrap([reach], np.median, resamples=resamples, seed=seed)
        add(
            "steps_to_reach",
            group.label,
            "",
            f"<= {threshold:g}",
            "median",
            median,
            len(reach),
            False,
        )
        share = stats.bootstrap(
            [reach <= group.steps[-1]], stats.mean, resamples=resamples, seed=seed
        )
        add("reached", group.label, "", f"<= {threshold:g}", "share", share, len(reach), False)
    return pd.DataFrame(rows)


def curve_steps(steps: np.ndarray, dense: int = 100, points: int = 120) -> np.ndarray:
    """The steps a curve's band is computed at: every step up to `dense`, then `points`
    log-spaced ones and every multiple of 100 up to the last (a band at every one of 2000
    steps adds nothing seen, and costs a bootstrap each)."""
    steps = np.asarray(steps)
    later = steps[steps > dense]
    if later.size == 0:
        return steps
    spaced = np.unique(np.geomspace(later[0], later[-1], points).round().astype(steps.dtype))
    chosen = np.union1d(spaced, later[(later % 100 == 0) | (later == later[-1])])
    return np.union1d(steps[steps <= dense], chosen[np.isin(chosen, later)])


def curve_bands(group: Group, resamples: int, seed: int) -> pd.DataFrame:
    """The mean curve of a group with its bootstrap band: columns group, step, mean, lo, hi."""
    assert group.steps is not None and group.curves is not None, "a group with curves"
    keep = np.isin(group.steps, curve_steps(group.steps))
    band = stats.bootstrap([group.curves[:, keep]], stats.mean, resamples=resamples, seed=seed)
    return pd.DataFrame(
        {
            "group": group.label,
            "step": group.steps[keep],
            "mean": band.point,
            "lo": band.lo,
            "hi": band.hi,
        }
    )


def paired_curves(
    groups: list[Group], resamples: int, seed: int, against: str | None = None
) -> pd.DataFrame:
    """For each pair of groups with curves over the same steps, `group - baseline` per step
    with its bootstrap band (paired where they share true models): columns group, baseline,
    paired, step, mean, lo, hi."""
    frames = []
    with_curves = [g for g in groups if g.curves is not None]
    names = {g.label for g in with_curves} | {g.method for g in with_curves}
    if against is not None and against not in names:
        return pd.DataFrame()
    for group, baseline in pairs(with_curves, against):
        # groups with curves have their steps
        assert group.steps is not None and group.curves is not None
        assert baseline.steps is not None and baseline.curves is not None
        if not np.array_equal(group.steps, baseline.steps):
            continue
        keep = np.isin(group.steps, curve_steps(group.steps))
        x, y, is_paired = pair_values(
            group, baseline, group.curves[:, keep], baseline.curves[:, keep]
        )
        band = stats.difference(
            x,
            y,
            paired=is_paired,
            resamples=resamples,
            seed=seed,
        )
        frames.append(
            pd.DataFrame(
                {
                    "group": group.label,
                    "baseline": baseline.label,
                    "paired": is_paired,
                    "step": group.steps[keep],
                    "mean": band.point,
                    "lo": band.lo,
                    "hi": band.hi,
                }
            )
        )
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def crossover(curve: pd.DataFrame) -> str:
    """Where one of a pair overtakes the other, in words, from `paired_curves` rows of one
    pair (the steps evaluated, `curve_steps`): the steps where the baseline is significantly
    ahead, and the step from which the group is significantly ahead at every later step."""
    group, baseline = curve["group"].iloc[0], curve["baseline"].iloc[0]
    steps = curve["step"].to_numpy()
    ahead = steps[(curve["lo"] > 0).to_numpy()]
    behind = (curve["hi"] < 0).to_numpy()
    tail = np.minimum.accumulate(behind[::-1])[::-1]
    parts = []
    if ahead.size:
        parts.append(
            f"{baseline} significantly ahead of {group} at {ahead.size} of the {len(steps)} "
            f"steps evaluated, between steps {ahead[0]} and {ahead[-1]}"
        )
    if tail.any():
        parts.append(
            f"{group} significantly ahead of {baseline} at every step evaluated from "
            f"{steps[tail][0]}"
        )
    else:
        parts.append(f"{group} not significantly ahead of {baseline} for good by the last step")
    return "; ".join(parts)


def stage_bands(group: Group, window: int, resamples: int, seed: int) -> pd.DataFrame:
    """The share of seeds placing at each height per step with bootstrap bands: columns
    group, step, height, mean, lo, hi."""
    assert group.steps is not None and group.states is not None, "a group with states"
    keep = np.isin(group.steps, curve_steps(group.steps))
    bands = stats.stage_bands(
        group.states, group.n_blocks, window, keep, resamples=resamples, seed=seed
    )
    return pd.concat(
        [
            pd.DataFrame(
                {
                    "group": group.label,
                    "step": group.steps[keep],
                    "height": h,
                    "mean": b.point,
                    "lo": b.lo,
                    "hi": b.hi,
                }
            )
            for h, b in bands.items()
        ],
        ignore_index=True,
    )


def _cell(row: pd.Series | None, digits: int = 3) -> str:
    if row is None:
        return "—"
    return f"{row['value']:.{digits}f} [{row['lo']:.{digits}f}, {row['hi']:.{digits}f}]"


RANKED_AFTER = 6  # beyond this many groups, and with no --against, a comparison ranks them


def ranking(table: pd.DataFrame, best: str) -> pd.DataFrame:
    """Every group ranked by its mean final value (`statistics` rows), with its interval, its
    difference to the best group (`best`; it must be the baseline of every difference) and
    P(lower than the best), each with its interval.

    Returns:
      Columns rank, group, n_seeds, mean, lo, hi, vs_best, vs_best_lo, vs_best_hi,
      p_lower, p_lower_lo, p_lower_hi, paired; the best first (its differences 0, NaN P).
    """
    at = table[table["point"] == "final"]
    means = at[(at["table"] == "aggregate") & (at["statistic"] == "mean")]
    diffs = at[(at["table"] == "difference") & (at["statistic"] == "mean")]
    diffs = diffs[diffs["baseline"] == best].set_index("group")
    better = at[(at["table"] == "improvement") & (at["baseline"] == best)].set_index("group")
    rows = []
    for row in means.itertuples():
        entry: dict[str, Any] = {
            "group": row.group,
            "n_seeds": row.n_seeds,
            "mean": row.value,
            "lo": row.lo,
            "hi": row.hi,
        }
        if row.group == best:
            entry |= {"vs_best": 0.0, "vs_best_lo": 0.0, "vs_best_hi": 0.0, "paired": None}
            entry |= {"p_lower": np.nan, "p_lower_lo": np.nan, "p_lower_hi": np.nan}
        else:
            diff, p_lower = diffs.loc[row.group], better.loc[row.group]
            entry |= {
                "vs_best": diff["value"],
                "vs_best_lo": diff["lo"],
                "vs_best_hi": diff["hi"],
                "paired": bool(diff["paired"]),
                "p_lower": p_lower["value"],
                "p_lower_lo": p_lower["lo"],
                "p_lower_hi": p_lower["hi"],
            }
        rows.append(entry)
    columns = ["group", "n_seeds", "mean", "lo", "hi", "vs_best", "vs_best_lo", "vs_best_hi"]
    frame = pd.DataFrame(rows, columns=[*columns, "p_lower", "p_lower_lo", "p_lower_hi", "paired"])
    order = np.lexsort((frame["group"] != best, frame["mean"].to_numpy()))
    frame = frame.iloc[order].reset_index(drop=True)
    frame.insert(0, "rank", np.arange(1, len(frame) + 1))
    return frame


def ranked_markdown(frame: pd.DataFrame, metric: str) -> str:
    """The ranking (`ranking`) as a table for stats.md."""
    best = frame.iloc[0]["group"]
    lines = [
        f"### {metric} at the final step: every group ranked, each against the best ({best})",
        "",
        "| rank | group | seeds | mean [95% CI] | − best [95% CI] | P(lower than best) | paired |",
        "|---:|---|---:|---:|---:|---:|---|",
    ]
    for row in frame.itertuples():
        first = row.rank == 1
        vs = "" if first else f"{row.vs_best:+.3g} [{row.vs_best_lo:+.3g}, {row.vs_best_hi:+.3g}]"
        p = "" if first else f"{row.p_lower:.2f} [{row.p_lower_lo:.2f}, {row.p_lower_hi:.2f}]"
        paired_text = "" if first else ("yes" if row.paired else "no")
        lines.append(
            f"| {row.rank} | {row.group} | {row.n_seeds} | {row.mean:.3g} "
            f"[{row.lo:.3g}, {row.hi:.3g}] | {vs} | {p} | {paired_text} |"
        )
    return "\n".join(lines) + "\n"


def markdown(table: pd.DataFrame, metric: str, threshold: float) -> str:
    """stats.md: the comparison's tables, ready to paste into a paper."""
    lines = []

    def lookup(rows: pd.DataFrame, **where: str) -> pd.Series | None:
        mask = np.ones(len(rows), bool)
        for key, value in where.items():
            mask &= (rows[key] == value).to_numpy()
        return rows[mask].iloc[0] if mask.any() else None

    aggregate = table[table["table"] == "aggregate"]
    points = list(pd.unique(aggregate["point"]))
    if not aggregate.empty:
        lines += [
            f"### {metric}: mean and IQM over seeds, 95% stratified bootstrap intervals",
            "",
            "| method | seeds | " + " | ".join(f"{p} mean | {p} IQM" for p in points) + " |",
            "|---|---:|" + "---:|---:|" * len(points),
        ]
        for group in pd.unique(aggregate["group"]):
            rows = aggregate[aggregate["group"] == group]
            cells = [
                _cell(lookup(rows, point=p, statistic=s)) for p in points for s in ("mean", "iqm")
            ]
            lines.append(f"| {group} | {rows['n_seeds'].max()} | " + " | ".join(cells) + " |")
    difference = table[table["table"] == "difference"]
    improvement = table[table["table"] == "improvement"]
    if not difference.empty:
        lines += [
            "",
            f"### {metric}: differences (row − baseline; negative: row ahead) and "
            "probability of improvement P(row < baseline)",
            "",
            "| row − baseline | paired | "
            + " | ".join(f"{p} mean diff | {p} P(improvement)" for p in points)
            + " |",
            "|---|---|" + "---:|---:|" * len(points),
        ]
        for (group, baseline), rows in difference.groupby(["group", "baseline"], sort=False):
            better = improvement[
                (improvement["group"] == group) & (improvement["baseline"] == baseline)
            ]
            cells = []
            for p in points:
                cells += [
                    _cell(lookup(rows, point=p, statistic="mean")),
                    _cell(lookup(better, point=p), 2),
                ]
            paired_text = "yes" if rows["paired"].iloc[0] else "no"
            lines.append(f"| {group} − {baseline} | {paired_text} | " + " | ".join(cells) + " |")
    reach = table[table["table"] == "steps_to_reach"]
    if not reach.empty:
        share = table[table["table"] == "reached"]
        lines += [
            "",
            f"### Steps until {metric} <= {threshold:g} (never: counts as steps + 1)",
            "",
            "| method | median steps | share of seeds that reach it |",
            "|---|---:|---:|",
        ]
        for row in reach.itertuples():
            reached = share[share["group"] == row.group].iloc[0]
            lines.append(
                f"| {row.group} | {row.value:.0f} [{row.lo:.0f}, {row.hi:.0f}] | "
                f"{reached['value']:.2f} [{reached['lo']:.2f}, {reached['hi']:.2f}] |"
            )
    return "\n".join(lines) + "\n"
