"""The paper's figures, drawn from result tables with matplotlib."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import os
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from jaxcur.analysis.frames import SWEEP_FIXED, UNSWEPT
from jaxcur.io.files import write_atomic

METHOD_STYLE = {
    "random": {"color": "tab:gray", "label": "random"},
    "optimistic": {"color": "tab:blue", "label": "optimistic initialization"},
    "curiosity": {"color": "tab:red", "label": "curiosity (learning progress)"},
    "info_gain": {"color": "tab:orange", "label": "information gain"},
    "kl": {"color": "tab:purple", "label": "KL of the transition model"},
    "error_reduction": {"color": "tab:brown", "label": "error reduction"},
    "count": {"color": "tab:olive", "label": "count bonus"},
    "true_progress": {"color": "black", "label": "true progress (oracle)", "linestyle": "--"},
}
PANELS = (
    ("distance", r"$\sum_s \|w_s - u_s\|^2$", "Distance to the true model (paper Fig. 5)"),
    ("margin_error", r"$\sum_{s,a} (w_s x_a - \mathrm{clip}(u_s x_a))^2$", "Margin error"),
)


def save_png(fig: Figure, path: str | os.PathLike) -> None:
    """Writes `fig` to `path` as a PNG at 120 dpi, atomically, then closes it."""
    try:
        write_atomic(path, lambda tmp: fig.savefig(tmp, format="png", dpi=120))
    finally:
        plt.close(fig)


def fig5(curves: pd.DataFrame) -> Figure:
    """Learning curves: mean over seeds with the 95% interval as a band, one line a method;
    a panel a metric, on a linear step axis (paper Fig. 5) and below on a log one (the early
    crossover: who leads in the first tens of steps).

    Args:
      curves: rows of `results.curves_frame`, for one or more methods.
    """
    fig, grid = plt.subplots(2, 2, figsize=(11, 8.2), constrained_layout=True)
    n_seeds = int(curves["n_seeds"].max())
    # top row: steps on a linear axis (the paper's); bottom row: the same curves from step 1
    # on a log axis, where the early steps, and who leads in them, can be seen
    for row, log in zip(grid, (False, True), strict=True):
        for ax, (metric, ylabel, title) in zip(row, PANELS, strict=True):
            for method, frame in curves.groupby("method", sort=False, observed=True):
                if log:
                    frame = frame[frame["step"] >= 1]
                style = METHOD_STYLE.get(str(method), {"label": str(method)})
                (line,) = ax.plot(frame["step"], frame[f"{metric}_mean"], **style)
                ax.fill_between(
                    frame["step"],
                    frame[f"{metric}_lo"],
                    frame[f"{metric}_hi"],
                    color=line.get_color(),
                    alpha=0.25,
                    linewidth=0,
                )
            ax.set_xlabel("step (log)" if log else "step")
            ax.set_ylabel(ylabel)
            ax.set_title(f"{title}, early steps" if log else title)
            if log:
                ax.set_xscale("log")
            ax.set_ylim(bottom=0)
            ax.grid(alpha=0.3, which="both" if log else "major")
    grid[0][0].legend(title=f"mean ± 95% CI, {n_seeds} seeds")
    return fig


def method_order(methods: pd.Series) -> list[str]:
    """The distinct methods as strings, in the order they first appear."""
    return [str(method) for method in pd.unique(methods.astype(str))]


def default_method(methods: list[str]) -> str:
    """The method a figure of one method draws by default: curiosity if present, else the
    first of `methods` (which must not be empty)."""
    return "curiosity" if "curiosity" in methods else methods[0]


def fig6(stages: pd.DataFrame, n_blocks: int) -> Figure:
    """Developmental stages: share of placements at each height over steps, a panel a method.

    Args:
      stages: rows of `jaxcur.analysis.stats.stage_shares` (paper Fig. 6).
      n_blocks: N; one stacked band per height 0..N-1.
    """
    heights = [f"h{h}" for h in range(n_blocks)]
    missing = [name for name in heights if name not in stages.columns]
    if missing:
        raise ValueError(f"stages lack the height columns {missing} for n_blocks={n_blocks}")
    methods = method_order(stages["method"])
    if not methods:
        raise ValueError("stages has no rows to plot")
    fig, axes = plt.subplots(
        1, len(methods), figsize=(5.2 * len(methods) + 1.2, 4.2), constrained_layout=True
    )
    axes = [axes] if len(methods) == 1 else list(axes)
    colors = plt.get_cmap("viridis")([h / max(n_blocks - 1, 1) for h in range(n_blocks)])
    names = stages["method"].astype(str)
    for ax, method in zip(axes, methods, strict=True):
        frame = stages[names == method].sort_values("step")
        ax.stackplot(
            frame["step"],
            *(frame[name] for name in heights),
            labels=[f"height {h}" for h in range(n_blocks)],
            colors=colors,
            alpha=0.85,
        )
        ax.set_xlabel("step")
        ax.set_ylabel("share of placements")
        ax.set_title(f"{method}: developmental stages (paper Fig. 6)")
        ax.set_ylim(0, 1)
        if frame["step"].max() > frame["step"].min():
            ax.set_xlim(frame["step"].min(), frame["step"].max())
    axes[-1].legend(loc="center left", bbox_to_anchor=(1.02, 0.5), title="placed at")
    return fig


def fig7(trace: pd.DataFrame, method: str, seed: int, heights: tuple[int, ...] = (1, 2)) -> Figure:
    """Learning progress (left) and predicted P(stable) (right) per action (paper Fig. 7).

    The left panels draw the reward the agent plans on (the `reward` column: for `curiosity`
    the learning progress as `agent.reward` reads it, by default realised at each pair's last
    try); a trace written without it draws the expected LP (`learning_progress`).

    Args:
      trace: long table with columns method, seed, step, height, action, learning_progress,
        p_stable and (optionally) reward, one row per (method, seed, step, height, action).
      method, seed: the traced run to draw.
      heights: one row of panels per height.
    """
    methods = method_order(trace["method"])
    if method not in methods:
        raise ValueError(f"trace has no rows for method {method!r}; traced methods: {methods}")
    rows = trace[trace["method"].astype(str) == method]
    seeds = sorted(int(s) for s in rows["seed"].unique())
    rows = rows[rows["seed"] == seed]
    if rows.empty:
        raise ValueError(
            f"trace has no rows for method {method!r} seed {seed}; traced seeds of {method!r}: "
            f"{seeds}"
        )
    traced = sorted(int(h) for h in rows["height"].unique())
    missing = [h for h in heights if h not in traced]
    if missing:
        raise ValueError(f"trace has no rows for heights {missing}; traced heights: {traced}")
    left_values = "reward" if "reward" in rows and rows["reward"].notna().all() else None
    left_label = "reward planned on" if method != "curiosity" else "learning progress"
    if left_values is None:
        left_values, left_label = "learning_progress", "expected learning progress"
    fig, axes = plt.subplots(
        len(heights), 2, figsize=(11, 3.4 * len(heights)), constrained_layout=True, squeeze=False
    )
    for (left, right), height in zip(axes, heights, strict=True):
        at = rows[rows["height"] == height]
        progress = at.pivot(index="step", columns="action", values=left_values)
        stable = at.pivot(index="step", columns="action", values="p_stable")
        for action in progress.columns:
            left.plot(progress.index, progress[action], label=f"action {action}")
            right.plot(stable.index, stable[action], label=f"action {action}")
        right.axhline(0.5, color="black", linestyle="--", linewidth=0.8, label="_p = 0.5")
        left.set_title(f"height {height}: {left_label} (Fig. 7 left)")
        left.set_ylabel(left_label)
        right.set_title(f"height {height}: P(stable) (Fig. 7 right)")
        right.set_ylabel("P(stable)")
        right.set_ylim(-0.02, 1.02)
        for ax in (left, right):
            ax.set_xlabel("step")
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize="small", ncol=2)
    fig.suptitle(f"{method}, seed {seed}")
    return fig


# --- Sweeps: the table of results.sweep_table over the swept grid ------------------------------


def _is_null(value) -> bool:
    return value is None or value is pd.NA or (isinstance(value, float) and value != value)


def _level_key(value) -> tuple:
    """Orders grid values: null first, then numbers ascending, then the rest as text."""
    if _is_null(value):
        return (0, 0.0, "")
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return (1, float(value), "")
    return (2, 0.0, str(value))


def _level_text(value) -> str:
    if _is_null(value):
        return "null"
    if isinstance(value, float):
        return format(value, "g")
    return str(value)


def _cell(value) -> object:
    """A hashable grid label for `value` that treats every null alike (NumPy scalars unboxed)."""
    if hasattr(value, "dtype") and hasattr(value, "item"):
        value = value.item()
    return None if _is_null(value) else value


def swept_keys(table: pd.DataFrame) -> list[str]:
    """The config columns of a sweep table that take more than one value, sorted by name,
    but those that change no method's rows (`frames.UNSWEPT`: chunk, trace_seeds, ...)."""
    keys = []
    for key in sorted(c for c in table.columns if c not in SWEEP_FIXED and c not in UNSWEPT):
        if len({_cell(value) for value in table[key]}) > 1:
            keys.append(key)
    return keys


def sweep_means(table: pd.DataFrame, value: str, keys: list[str]) -> pd.DataFrame:
    """Mean of `value` per method and grid point of `keys` (over seeds and the other keys).

    Returns:
      Columns method, *keys, mean; a null key value is None; rows sorted by method (in order
      of first appearance) then by the grid values.
    """
    frame = pd.DataFrame({key: [_cell(v) for v in table[key]] for key in keys})
    frame.insert(0, "method", table["method"].astype(str).to_numpy())
    frame["mean"] = table[value].to_numpy(dtype=float)
    rows = []
    for method in method_order(table["method"]):
        at = frame[frame["method"] == method]
        groups: dict[tuple, list[float]] = {}
        for point, mean in zip(
            at[keys].itertuples(index=False, name=None), at["mean"], strict=True
        ):
            groups.setdefault(tuple(_cell(v) for v in point), []).append(mean)
        for point in sorted(groups, key=lambda p: [_level_key(v) for v in p]):
            rows.append((method, *point, sum(groups[point]) / len(groups[point])))
    return pd.DataFrame(rows, columns=["method", *keys, "mean"])


def sweep_heatmaps(table: pd.DataFrame, value: str) -> Figure:
    """Mean over seeds of `value` over the swept grid, one panel a method.

    With two or more swept keys (override columns taking more than one value; see
    `swept_keys`), a heatmap of the first two by name: x is the first, y the second; the image
    of a panel is the array [y level, x level] of the means (NaN where the grid has no run),
    on one color scale shared by the panels of a row, with a colorbar at the row's end. A
    third swept key and beyond are never averaged over: the figure has one row of panels per
    combination of their values, each titled with it. With one swept key, the means as points
    joined by a line (x: the key; y: the mean). With none, the same over the runs. Every cell
    or point is annotated with its number.

    Args:
      table: rows of `results.sweep_table`.
      value: the column to draw, e.g. 'final_distance' or 'distance_auc'.
    """
    if value not in table.columns or value in SWEEP_FIXED[:3]:
        raise ValueError(f"the sweep table has no value column {value!r}: {list(table.columns)}")
    methods = method_order(table["method"])
    if not methods:
        raise ValueError("the sweep table has no rows to plot")
    swept = swept_keys(table) or ["run"]
    keys, others = swept[:2], swept[2:]
    # one row of panels per combination of the other swept keys' values (none: one row)
    # (object columns: a null stays None, one level, where a float column would make it NaN)
    cells = pd.DataFrame(
        {
            key: pd.Series([_cell(v) for v in table[key]], index=table.index, dtype=object)
            for key in others
        },
        index=table.index,
    )
    combos = sorted(
        {tuple(row) for row in cells.itertuples(index=False, name=None)} if others else {()},
        key=lambda combo: [_level_key(v) for v in combo],
    )
    width = 0.9 * len({_cell(v) for v in table[keys[0]]}) + 2.4 if len(keys) == 2 else 4.8
    fig, grid = plt.subplots(
        len(combos),
        len(methods),
        figsize=(max(width, 4.0) * len(methods) + 1.2, 4.2 * len(combos)),
        constrained_layout=True,
        squeeze=False,
    )
    for row_axes, combo in zip(grid, combos, strict=True):
        at = np.ones(len(table), bool)
        for key, level in zip(others, combo, strict=True):
            at &= np.array([_cell(v) == level for v in cells[key]], bool)
        part = table[at]
        means = sweep_means(part, value, keys)
        levels = [sorted({_cell(v) for v in means[key]}, key=_level_key) for key in keys]
        axes = list(row_axes)
        if len(keys) == 2:
            _draw_heatmaps(fig, axes, methods, means, keys, levels, value)
        else:
            _draw_lines(axes, methods, means, keys[0], levels[0], value)
        where = ", ".join(f"{k}={_level_text(v)}" for k, v in zip(others, combo, strict=True))
        for ax, method in zip(axes, methods, strict=True):
            title = f"{method}: mean {value}"
            ax.set_title(f"{title}\n{where}" if where else title)
    return fig


def _draw_heatmaps(fig, axes, methods, means, keys, levels, value) -> None:
    import numpy as np

    (x_key, y_key), (x_levels, y_levels) = keys, levels
    x_at = {level: i for i, level in enumerate(x_levels)}
    y_at = {level: i for i, level in enumerate(y_levels)}
    grids = []
    for method in methods:
        grid = np.full((len(y_levels), len(x_levels)), np.nan)
        rows = means[means["method"] == method]
        for x, y, mean in zip(rows[x_key], rows[y_key], rows["mean"], strict=True):
            grid[y_at[_cell(y)], x_at[_cell(x)]] = mean
        grids.append(grid)
    finite = np.concatenate([grid[np.isfinite(grid)] for grid in grids])
    low, high = (finite.min(), finite.max()) if len(finite) else (0.0, 1.0)
    norm = matplotlib.colors.Normalize(vmin=low, vmax=high if high > low else low + 1.0)
    cmap = plt.get_cmap("viridis")
    image = None
    for ax, grid in zip(axes, grids, strict=True):
        image = ax.imshow(
            np.ma.masked_invalid(grid), origin="lower", cmap=cmap, norm=norm, aspect="auto"
        )
        for (row, col), mean in np.ndenumerate(grid):
            if np.isfinite(mean):
                color = "black" if norm(mean) > 0.5 else "white"
                ax.text(col, row, f"{mean:.3g}", ha="center", va="center", color=color)
        ax.set_xticks(range(len(x_levels)), [_level_text(v) for v in x_levels])
        ax.set_yticks(range(len(y_levels)), [_level_text(v) for v in y_levels])
        ax.set_xlabel(x_key)
        ax.set_ylabel(y_key)
    fig.colorbar(image, ax=axes, label=f"mean {value}")


def _draw_lines(axes, methods, means, key, levels, value) -> None:
    numeric = all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and not _is_null(v) for v in levels
    )
    at = {level: (float(level) if numeric else i) for i, level in enumerate(levels)}
    for ax, method in zip(axes, methods, strict=True):
        rows = means[means["method"] == method]
        xs = [at[_cell(v)] for v in rows[key]]
        ys = list(rows["mean"])
        style = METHOD_STYLE.get(method, {})
        ax.plot(xs, ys, marker="o", color=style.get("color"))
        for x, y in zip(xs, ys, strict=True):
            ax.annotate(f"{y:.3g}", (x, y), textcoords="offset points", xytext=(0, 6), ha="center")
        if not numeric:
            ax.set_xticks(range(len(levels)), [_level_text(v) for v in levels])
        ax.set_xlabel(key)
        ax.set_ylabel(f"mean {value}")
        ax.grid(alpha=0.3)


def best_worst_curves(
    curves: dict[str, pd.DataFrame], best: str, worst: str, method: str
) -> Figure:
    """Distance to the true model (mean and 95% band) of the best and worst run of a method.

    Args:
      curves: rows of a run's curves.csv (`results.curves_frame`) per run, keyed by the label
        the run gets in the legend (its override string).
      best, worst: the keys of the two runs to draw (the same key draws one run).
      method: the method whose curves are drawn.
    """
    missing = [key for key in (best, worst) if key not in curves]
    if missing:
        raise ValueError(f"no curves for {missing}; curves are given for {sorted(curves)}")
    fig, ax = plt.subplots(figsize=(7.5, 4.4), constrained_layout=True)
    picks = [("best", best, "tab:green"), ("worst", worst, "tab:purple")]
    if best == worst:
        picks = [("best = worst", best, "tab:green")]
    for role, key, color in picks:
        frame = curves[key]
        frame = frame[frame["method"].astype(str) == method].sort_values("step")
        if frame.empty:
            raise ValueError(f"the curves of {key!r} have no rows for method {method!r}")
        ax.plot(frame["step"], frame["distance_mean"], color=color, label=f"{role}: {key}")
        ax.fill_between(
            frame["step"],
            frame["distance_lo"],
            frame["distance_hi"],
            color=color,
            alpha=0.25,
            linewidth=0,
        )
    ax.set_xlabel("step")
    ax.set_ylabel(PANELS[0][1])
    ax.set_title(f"{method}: best and worst run by mean final distance")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    # Below the axes: override strings are long, and the curves fill the panel.
    ax.legend(
        title="mean ± 95% CI", fontsize="small", loc="upper center", bbox_to_anchor=(0.5, -0.14)
    )
    return fig


def sweep_curves(
    curves: pd.DataFrame, keys: list[str], metric: str = "distance", labelled: int = 8
) -> Figure:
    """A vectorized sweep's learning curves of `metric`: one panel a method, one line a grid
    point (mean over seeds) named by its values of `keys`, on a log step axis.

    With at most `labelled` points every line has a label and its 95% band; with more, the
    best and the worst point by final mean have them, and the others are thin grey lines (the
    title says how many).

    Args:
      curves: rows of `sweep_tables.grid_curves`, for one or more methods.
      keys: the swept columns that name a point.
    """
    methods = method_order(curves["method"])
    fig, axes = _grid(len(methods), width=5.6, height=4.2)
    n_seeds = int(curves["n_seeds"].max())
    for ax, method in zip(axes, methods, strict=True):
        rows = curves[(curves["method"].astype(str) == method) & (curves["step"] >= 1)]
        points = []
        for values, frame in rows.groupby(
            [rows[k].map(_cell) for k in keys], sort=False, dropna=False
        ):
            values = values if isinstance(values, tuple) else (values,)
            name = " ".join(f"{k}={_level_text(v)}" for k, v in zip(keys, values, strict=True))
            frame = frame.sort_values("step")
            points.append((float(frame[f"{metric}_mean"].iloc[-1]), name, frame))
        points.sort(key=lambda point: point[0])
        every = len(points) <= labelled
        shown = points if every else [points[0], points[-1]]
        if not every:
            for _, _, frame in points[1:-1]:
                ax.plot(frame["step"], frame[f"{metric}_mean"], color="0.6", lw=0.7, alpha=0.6)
        colors = plt.get_cmap("viridis")(np.linspace(0, 0.9, len(shown)))
        for (_, name, frame), color in zip(shown, colors, strict=True):
            role = "" if every else ("best: " if frame is points[0][2] else "worst: ")
            ax.plot(frame["step"], frame[f"{metric}_mean"], color=color, label=f"{role}{name}")
            ax.fill_between(
                frame["step"],
                frame[f"{metric}_lo"],
                frame[f"{metric}_hi"],
                color=color,
                alpha=0.2,
                linewidth=0,
            )
        extra = "" if every else f" ({len(points) - 2} other points in grey)"
        ax.set_title(f"{method}: {len(points)} grid points{extra}", fontsize="medium")
        ax.set_xscale("log")
        ax.set_xlabel("step (log)")
        ax.set_ylabel(dict((p[0], p[1]) for p in PANELS)[metric])
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3, which="both")
        ax.legend(title=f"mean ± 95% CI, {n_seeds} seeds", fontsize="x-small")
    return fig


def _style(label: str, index: int) -> dict:
    """A group's line style: its method's (METHOD_STYLE) where the label starts with one."""
    method = label.split(" ")[0]
    style: dict[str, Any] = dict(METHOD_STYLE.get(method, {}))
    style.setdefault("color", plt.get_cmap("tab10")(index % 10))
    style["label"] = label
    return style


def _grid(n: int, width: float = 4.6, height: float = 3.6) -> tuple[Figure, list]:
    cols = min(n, 4)
    rows = -(-n // cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(width * cols, height * rows), squeeze=False, constrained_layout=True
    )
    flat = list(axes.ravel())
    for ax in flat[n:]:
        ax.set_visible(False)
    return fig, flat[:n]


def compare_curves(bands: pd.DataFrame, metric: str) -> Figure:
    """Mean curve per group with its 95% bootstrap band (rows of `compare.curve_bands`); a
    group in its method's colour where it is the method's only group, else in its own."""
    fig, ax = plt.subplots(figsize=(8, 4.6), constrained_layout=True)
    groups = list(bands.groupby("group", sort=False))
    methods = [str(group).split(" ")[0] for group, _ in groups]
    # a method's own colour only where it names one group; else a colour a group
    palette = plt.get_cmap("tab10" if len(groups) <= 10 else "tab20")
    for index, (group, rows) in enumerate(groups):
        style = _style(str(group), index)
        if methods.count(methods[index]) > 1:
            style["color"] = palette(index % palette.N)
        ax.plot(rows["step"], rows["mean"], **style)
        ax.fill_between(rows["step"], rows["lo"], rows["hi"], color=style["color"], alpha=0.2, lw=0)
    ax.set_xscale("log")
    ax.set_xlabel("step (log)")
    ax.set_ylabel(metric)
    ax.set_title(f"{metric}: mean over seeds, 95% bootstrap band")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize="small", loc="upper center", bbox_to_anchor=(0.5, -0.15), ncol=2)
    return fig


def ranked_intervals(frame: pd.DataFrame, metric: str) -> Figure:
    """Every group's mean final value with its 95% interval, best at the top, and beside it
    its difference to the best with its interval (rows of `compare.ranking`); one row of text
    a group, so it reads at 30 groups and more."""
    n = len(frame)
    fig, (left, right) = plt.subplots(
        1, 2, figsize=(12, 1.2 + 0.28 * n), sharey=True, constrained_layout=True
    )
    y = np.arange(n)[::-1]
    drawn = (
        (left, "mean", "lo", "hi", "tab:blue"),
        (right, "vs_best", "vs_best_lo", "vs_best_hi", "tab:red"),
    )
    for ax, column, low, high, color in drawn:
        point = frame[column]
        error = [point - frame[low], frame[high] - point]
        ax.errorbar(point, y, xerr=error, fmt="o", ms=3, color=color, capsize=2)
    left.set_yticks(y, [f"{r} {g}" for r, g in zip(frame["rank"], frame["group"], strict=True)])
    left.tick_params(axis="y", labelsize="small")
    left.set_xlabel(f"final {metric}: mean, 95% bootstrap CI")
    left.set_title(f"{n} groups ranked by final {metric}")
    right.axvline(0.0, color="black", linewidth=0.8)
    right.set_xlabel("this − best, 95% CI (> 0: behind the best)")
    right.set_title("difference to the best, rank 1 (paired where seeds are shared)")
    for ax in (left, right):
        ax.grid(alpha=0.3, axis="x")
    return fig


def paired_differences(curves: pd.DataFrame, metric: str) -> Figure:
    """One panel a pair: `group - baseline` per step with its 95% bootstrap band (rows of
    `compare.paired_curves`); where the band leaves zero, one overtakes the other."""
    pairs = list(curves.groupby(["group", "baseline"], sort=False))
    fig, axes = _grid(len(pairs))
    for ax, ((group, baseline), rows) in zip(axes, pairs, strict=True):
        ax.plot(rows["step"], rows["mean"], color="tab:red")
        ax.fill_between(rows["step"], rows["lo"], rows["hi"], color="tab:red", alpha=0.25, lw=0)
        ax.axhline(0.0, color="black", linewidth=0.8)
        ax.set_xscale("log")
        ax.set_xlabel("step (log)")
        kind = "paired" if rows["paired"].iloc[0] else "unpaired"
        ax.set_title(f"{group} − {baseline}\n({kind}; < 0: {group} ahead)", fontsize="small")
        ax.set_ylabel(f"{metric} difference")
        ax.grid(alpha=0.3, which="both")
    return fig


def profiles(values: dict[str, dict[str, pd.DataFrame]], metric: str) -> Figure:
    """Performance profiles, a panel a point: the share of seeds with `metric` at most tau,
    with its 95% bootstrap band. values: point -> group -> frame of tau, mean, lo, hi."""
    fig, axes = _grid(len(values))
    for ax, (point, groups) in zip(axes, values.items(), strict=True):
        for index, (group, rows) in enumerate(groups.items()):
            style = _style(group, index)
            ax.plot(rows["tau"], rows["mean"], **style)
            ax.fill_between(
                rows["tau"], rows["lo"], rows["hi"], color=style["color"], alpha=0.2, lw=0
            )
        ax.set_xlabel(f"{metric} at {point}: tau")
        ax.set_ylabel(f"share of seeds with {metric} <= tau")
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(f"performance profile, {point}")
        ax.grid(alpha=0.3)
    axes[-1].legend(fontsize="small", loc="lower right")
    return fig


def stage_bands(bands: pd.DataFrame) -> Figure:
    """Developmental stages over seeds (the paper's Fig. 6 as a population), a panel a group:
    the share of seeds placing at each height per step, 95% bootstrap bands (rows of
    `compare.stage_bands`)."""
    groups = list(bands.groupby("group", sort=False))
    fig, axes = _grid(len(groups), width=5.2, height=3.8)
    for ax, (group, rows) in zip(axes, groups, strict=True):
        heights = sorted(rows["height"].unique())
        colors = plt.get_cmap("viridis")([h / max(len(heights) - 1, 1) for h in heights])
        for height, color in zip(heights, colors, strict=True):
            line = rows[rows["height"] == height]
            ax.plot(line["step"], line["mean"], color=color, label=f"height {height}")
            ax.fill_between(line["step"], line["lo"], line["hi"], color=color, alpha=0.25, lw=0)
        ax.set_title(str(group), fontsize="small")
        ax.set_xlabel("step" if not str(group).startswith("robot") else "interaction")
        ax.set_ylabel("share of placements at the height")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[-1].legend(fontsize="small", title="placed upon", loc="center right")
    return fig
