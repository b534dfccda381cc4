"""Perception and calibration on random rendered scenes (paper §III-A "Perception", "Motor").

    python experiments/perception_eval.py                  # 50 scenes, clean images
    python experiments/perception_eval.py noise=true       # image noise std 8, light ±30%
    python experiments/perception_eval.py scenes=10 seed=3 perception.min_area=120

Calibrates the stand-in's camera from checkerboard views (`calibrate_sim`), renders
`scenes` random arrangements (`jaxcur.robot.simtools.scenes.random_scene`: blocks on the
table, touching, stacked), runs the per-frame pipeline the play loop runs
(`jaxcur.robot.pipeline.frame`, in `process_frame`) on each snapshot and scores it against
the sim's segmentation. Prints one row per scene, then as its last line one JSON
object: scenes, detection_recall, false_detections, centroid_err_px_max, angle_err_deg_max,
calib_err_mm_max (the detected centroid of every visible block with nothing on it, mapped
to the table at its true top height, against its true xy) and ms_per_frame_median (the
median wall time of `process_frame`). Writes the table (scenes.csv) and the JSON
(summary.json) into the run directory, with its manifest (DONE.json, jaxcur.io.store); a
directory holding this finished evaluation is not evaluated again.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported: render headless

import dataclasses
import json
import logging
import statistics
import time
from typing import Any, cast

import hydra
import numpy as np
import pandas as pd
from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

from jaxcur.apps import cli, launch
from jaxcur.config import from_mapping
from jaxcur.config.hydra import schema
from jaxcur.core.checks import ConfigError, check_bool, check_int, fail
from jaxcur.io import store
from jaxcur.robot.backends.sim import Sim, SimCamera, SimConfig, calibrate_sim
from jaxcur.robot.geometry import BLOCK_SIZE
from jaxcur.robot.pipeline import frame
from jaxcur.robot.pipeline.attention import Placement
from jaxcur.robot.pipeline.calibration import Calibration
from jaxcur.robot.pipeline.memory import WorldModel
from jaxcur.robot.pipeline.perception import Detection, PerceptionConfig
from jaxcur.robot.simtools import scenes
from jaxcur.robot.simtools.scenes import VISIBLE_PIXELS, Layout

log = logging.getLogger("perception_eval")


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    """The evaluation's settings, checked when built. Also Hydra's schema
    (`perception_eval_schema`): keys and types are checked when Hydra composes."""

    scenes: int = 50
    seed: int = 0
    noise: bool = False  # image noise and light changes on every snapshot
    image_noise: float = 8.0  # grey-level std when noise is on
    light_jitter: float = 0.3  # relative light spread when noise is on
    visible_pixels: int = VISIBLE_PIXELS
    perception: PerceptionConfig = dataclasses.field(default_factory=PerceptionConfig)

    def __post_init__(self) -> None:
        for key, minimum in (("scenes", 1), ("seed", 0), ("visible_pixels", 2)):
            check_int(key, getattr(self, key), minimum)
        check_bool("noise", self.noise)
        if not 0 <= self.image_noise <= 128:
            fail("image_noise", self.image_noise, "expected grey levels in [0, 128]")
        if not 0 <= self.light_jitter < 1:
            fail("light_jitter", self.light_jitter, "expected a number in [0, 1)")

    @property
    def sim(self) -> SimConfig:
        if not self.noise:
            return SimConfig()
        return SimConfig(image_noise=self.image_noise, light_jitter=self.light_jitter)


ConfigStore.instance().store(name="perception_eval_schema", node=schema(EvalConfig))


def parse(cfg: DictConfig) -> EvalConfig:
    """The typed config; raises ConfigError on any bad value."""
    # a DictConfig's container is a dict with str keys
    return from_mapping(EvalConfig, cast(dict[str, Any], OmegaConf.to_container(cfg, resolve=True)))


def process_frame(
    image: np.ndarray,
    perception: PerceptionConfig,
    calibration: Calibration,
    model: WorldModel,
    ranked: list[tuple[int, int]],
) -> tuple[dict[str, Detection], Placement | None]:
    """The per-frame host pipeline as the play loop runs it, timed as one unit (paper
    §III-A): `frame.look` (perception and the memory update) and `frame.attend`'s biased
    search for the best-ranked pair the scene admits."""
    seen = frame.look(image, model, calibration, perception)
    return seen.detections, frame.attend(seen.model, calibration).scene.search(ranked)


def _layout_text(layout: Layout) -> str:
    parts = ["<".join(s) for s in layout.stacks if len(s) > 1]
    parts += ["+".join(t) for t in layout.touching]
    return " ".join(parts) or "apart"


def run(config: EvalConfig) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Calibrates, renders and scores every scene; returns the table and the summary."""
    sim = Sim(config.sim)
    camera = SimCamera(sim, seed=config.seed + 1)
    rng = np.random.default_rng(config.seed)
    try:
        calibration = calibrate_sim(sim, camera)
        log.info("calibration: residual %.3f mm at the board corners", calibration.rms_mm)
        rows, times = [], []
        visible = detected = false = 0
        centroid_max = angle_max = calib_max = 0.0
        for k in range(config.scenes):
            layout = scenes.random_scene(sim, rng)
            poses = sim.block_poses()  # the snapshot renders; nothing moves until the next scene
            ranking = np.random.default_rng([config.seed, k])
            model = scenes.layout_model(layout, poses)
            ranked = scenes.random_ranking(model, ranking)
            image = camera.snapshot()
            work = (image, config.perception, calibration, model, ranked)
            if k == 0:
                process_frame(*work)  # warm-up, untimed: first calls allocate
            start = time.perf_counter()
            detections, _ = process_frame(*work)
            times.append((time.perf_counter() - start) * 1000.0)
            truth = scenes.visible_truth(sim, 1)
            scored = scenes.score(
                detections,
                truth,
                {c: p.yaw for c, p in poses.items()},
                config.visible_pixels,
            )
            calib = []
            for colour in layout.tops:
                if colour in scored.centroid_px:  # visible, detected, nothing on it
                    pose = poses[colour]
                    xy = calibration.pixel_to_table(
                        detections[colour].centroid, pose.position[2] + BLOCK_SIZE / 2
                    )
                    calib.append(float(np.linalg.norm(xy - pose.position[:2])) * 1000.0)
            visible += len(scored.visible)
            detected += len(scored.visible) - len(scored.missed)
            false += len(scored.false)
            c_err = max(scored.centroid_px.values(), default=0.0)
            a_err = max(scored.angle_deg.values(), default=0.0)
            m_err = max(calib, default=0.0)
            centroid_max, angle_max = max(centroid_max, c_err), max(angle_max, a_err)
            calib_max = max(calib_max, m_err)
            rows.append(
                {
                    "scene": k,
                    "layout": _layout_text(layout),
                    "visible": len(scored.visible),
                    "missed": ",".join(scored.missed) or "-",
                    "false": ",".join(scored.false) or "-",
                    "centroid_px": round(c_err, 3),
                    "angle_deg": round(a_err, 3),
                    "calib_mm": round(m_err, 3),
                    "ms": round(times[-1], 2),
                }
            )
    finally:
        sim.close()
    summary = {
        "scenes": config.scenes,
        "noise": config.noise,
        "detection_recall": detected / visible if visible else 1.0,
        "false_detections": false,
        "centroid_err_px_max": round(centroid_max, 4),
        "angle_err_deg_max": round(angle_max, 4),
        "calib_err_mm_max": round(calib_max, 4),
        "ms_per_frame_median": round(statistics.median(times), 3),
    }
    return pd.DataFrame(rows), summary


@hydra.main(version_base="1.3", config_path="../configs", config_name="perception_eval")
def hydra_main(cfg: DictConfig) -> None:
    with launch.job():
        try:
            config = parse(cfg)
        except ConfigError as error:
            launch.stop(f"bad config: {error}")
        ident = store.identity("perception_eval", dataclasses.asdict(config))
        out_dir, writer = launch.begin(ident)
        if writer is None:
            log.info("%s already holds this finished evaluation; its figures:", out_dir)
            table = pd.read_csv(out_dir / "scenes.csv")
            summary = json.loads((out_dir / "summary.json").read_text())
        else:
            table, summary = run(config)
            writer.write("scenes.csv", lambda tmp: table.to_csv(tmp, index=False))
            writer.write_json("summary.json", summary)
            writer.finish()
        print(table.to_string(index=False), flush=True)
        print(json.dumps(summary), flush=True)


def main() -> None:
    """The console script: `--help` answered at once (`cli.answer_help`), else Hydra's main."""
    cli.answer_help("perception_eval", "perception_eval")
    return launch.main(hydra_main)


if __name__ == "__main__":
    main()
