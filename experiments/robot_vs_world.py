"""Why the robot's choices differ from the abstract world's: a play population beside a
`--config-name robot_world` run, a window of interactions at a time (docs/results.md, "Does
the robot play the engine's game?").

    python experiments/robot_vs_world.py PLAY_SWEEP_DIR WORLD_RUN_DIR [--window 10]

For each window it prints, over the robot's finished runs: the share of placements on the
floor (height 0) and at height 2 (beside the world's), the share of the agent's own choices
on the floor (`chosen_state`, before the ranking fell through), the share of the admitted
pairs that are floor pairs (`adm_h0_a*` over all `adm_*`), the admitted actions per height,
and how often the ranking fell through (`rank` > 0).
Reads only finished, verified runs (`jaxcur.finished_runs`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

import jaxcur
from jaxcur.robot.log import ACTIONS, HEIGHTS, column, read_log


def robot_logs(sweep: Path) -> list[pd.DataFrame]:
    """The logs of the finished play runs under `sweep` (one per seed)."""
    finished, _ = jaxcur.finished_runs(sweep)
    logs = []
    for run_dir in sorted(finished):
        if (run_dir / "interactions.parquet").exists():
            logs.append(read_log(run_dir))
    return logs


def windows(robot: list[pd.DataFrame], world: pd.DataFrame, width: int) -> pd.DataFrame:
    """One row per window of `width` interactions (steps 1.. in the world, 0.. on the robot)."""
    frame = pd.concat(robot, ignore_index=True)
    adm = {h: frame[[column("adm", h, a) for a in ACTIONS]].sum(axis=1) for h in HEIGHTS}
    frame = frame.assign(
        admitted_total=sum(adm.values()),
        **{f"admitted_h{h}": adm[h] for h in HEIGHTS},
        window=frame["step"] // width,
    )
    frame["floor_admitted_share"] = frame["admitted_h0"] / frame["admitted_total"]
    world = world[world["method"] == "curiosity"].assign(window=(world["step"] - 1) // width)
    rows = []
    for w, part in frame.groupby("window"):
        abstract = world[world["window"] == w]
        rows.append(
            {
                "interactions": f"{w * width}-{w * width + width - 1}",
                "world floor": float(np.mean(abstract["state"] == 0)),
                "robot floor": float(np.mean(part["state"] == 0)),
                "robot chose floor": float(np.mean(part["chosen_state"] == 0)),
                "world h2": float(np.mean(abstract["state"] == 2)),
                "robot h2": float(np.mean(part["state"] == 2)),
                "floor share of admitted": float(part["floor_admitted_share"].mean()),
                **{f"actions at h{h}": float(part[f"admitted_h{h}"].mean()) for h in HEIGHTS},
                "fell through": float(np.mean(part["rank"] > 0)),
            }
        )
    return pd.DataFrame(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("play", type=Path, help="a jaxcur-play multirun directory")
    parser.add_argument("world", type=Path, help="a jaxcur-fig5 --config-name robot_world run")
    parser.add_argument("--window", type=int, default=10, help="interactions per row")
    args = parser.parse_args()
    logs = robot_logs(args.play)
    if not logs:
        parser.error(f"{args.play} holds no finished play run")
    world = jaxcur.read_table(args.world / "metrics.parquet", ["method", "step", "state"])
    print(f"{len(logs)} finished robot runs; the abstract world's curiosity seeds")
    table = windows(logs, world, args.window)
    print("| " + " | ".join(table.columns) + " |")
    print("|" + "---|" * len(table.columns))
    for row in table.itertuples(index=False):
        print("| " + " | ".join(v if isinstance(v, str) else f"{v:.2f}" for v in row) + " |")


if __name__ == "__main__":
    main()
