"""Hardware in the loop, over seeds: the real SO-101 rig (`robot=so101`) plays N interactions
on a fresh simulated rig (`jaxcur.robot.simtools.so101_world.SO101World`) per seed, its
person at the rig the loop's teacher, and one line a seed says how it ended (docs/robot.md,
"A simulated SO-101 rig").

    MUJOCO_GL=egl python experiments/so101_hil.py --seeds 0 1 2 --interactions 20

Each line: the seed, `ok` or `STOP` and why, the run's wall time, the median wall time and
host compute of an interaction, and the teacher's and the world's interventions.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from jaxcur.robot.log import read_log
from jaxcur.robot.play import PlayConfig, PlayStoppedError
from jaxcur.robot.rigs import recorded
from jaxcur.robot.rundir import open_player
from jaxcur.robot.simtools.so101_world import PLAY_AREA, SO101World


def play_seed(seed: int, interactions: int, root: Path) -> str:
    """Plays one seed on its own world under `root`; its line."""
    with SO101World(root / f"world{seed}") as world:
        robot = world.robot()
        config = PlayConfig(interactions=interactions, seed=seed, play_area=PLAY_AREA)

        run_dir = root / f"run{seed}"
        player = open_player(
            run_dir, config, recorded(robot), False, lambda c: world.rig(config, c)
        )
        assert player is not None and player.writer is not None  # a fresh run, started
        writer = player.writer
        start = time.perf_counter()
        try:
            player.run()
            ended = "ok"
        except PlayStoppedError as stop:
            ended = f"STOP {stop}"
        finally:
            player.rig.arm.close()
            writer.close()
        seconds = time.perf_counter() - start
    log = read_log(run_dir)
    taught = sum(text.count('"teacher_') for text in log["interventions"])
    return (
        f"seed {seed}: {ended}; {len(log)} interactions in {seconds:.0f} s, median wall "
        f"{log['wall_s'].median():.2f} s, host {log['host_ms'].median():.0f} ms; "
        f"teacher {taught}, world {len(world.interventions)}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--interactions", type=int, default=20)
    args = parser.parse_args()
    if args.interactions < 1:
        parser.error(f"--interactions {args.interactions}: expected at least 1")
    with tempfile.TemporaryDirectory() as root:
        for seed in args.seeds:
            print(play_seed(seed, args.interactions, Path(root)), flush=True)


if __name__ == "__main__":
    main()
