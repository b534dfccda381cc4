"""Perception (paper §III-A): block detection on rendered scenes of the MuJoCo stand-in.

Truth is the sim's segmentation (top-face pixels per block) and the blocks' true yaws; the
definitions of "visible" and of a false detection are those of `jaxcur.robot.simtools.scenes.score`.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from jaxcur.config import from_mapping
from jaxcur.core.checks import ConfigError
from jaxcur.robot.backends.sim import Sim, SimCamera, SimConfig
from jaxcur.robot.geometry import BLOCK_SIZE
from jaxcur.robot.pipeline import perception
from jaxcur.robot.pipeline.perception import ColourRule, PerceptionConfig, detect
from jaxcur.robot.simtools import scenes

NOISY = SimConfig(image_noise=8.0, light_jitter=0.3)  # the noise option
OFF_VIEW = 0.45  # metres: x beyond the camera's view (which ends near |x| = 0.32)


@pytest.fixture(scope="module")
def sim() -> Sim:
    world = Sim(SimConfig())
    yield world
    world.close()


def park(sim: Sim) -> None:
    """Moves every block off the camera's view."""
    for i, colour in enumerate(sim.colours):
        sim.set_block(colour, OFF_VIEW, -0.3 + 0.05 * i, BLOCK_SIZE / 2)


# ----- config and input checks ---------------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "named"),
    [
        ({"close_size": 4}, "perception.close_size=4"),
        ({"close_size": 0}, "perception.close_size=0"),
        ({"min_area": 0}, "perception.min_area=0"),
        ({"max_hole_area": -1}, "perception.max_hole_area=-1"),
        ({"rules": {}}, "perception.rules={}"),
        ({"rules": {"red": ColourRule(L=(200, 100))}}, "perception.rules.red.L=[200, 100]"),
        ({"rules": {"red": ColourRule(a=(0, 300))}}, "perception.rules.red.a=[0, 300]"),
        ({"rules": {"red": "bright"}}, "perception.rules.red='bright'"),
    ],
)
def test_bad_config_is_rejected_naming_key_and_value(kwargs: dict, named: str) -> None:
    with pytest.raises(ConfigError, match="is not allowed") as error:
        PerceptionConfig(**kwargs)
    assert named in str(error.value)


def test_config_from_a_mapping_builds_rules_and_rejects_unknown_keys() -> None:
    config = from_mapping(
        PerceptionConfig, {"min_area": 120, "rules": {"red": {"L": [60, 250]}}}, "perception"
    )
    assert config.min_area == 120
    assert config.rules == {"red": ColourRule(L=(60, 250))}  # given rules replace the defaults
    assert PerceptionConfig().rules == perception.DEFAULT_RULES
    with pytest.raises(ConfigError, match=r"perception\.min_aera"):
        from_mapping(PerceptionConfig, {"min_aera": 3}, "perception")
    with pytest.raises(ConfigError, match=r"perception\.rules\.red\.hue"):
        from_mapping(PerceptionConfig, {"rules": {"red": {"hue": [0, 10]}}}, "perception")


def test_the_schema_keeps_the_default_rules_and_merges_one_channel() -> None:
    """Hydra's schema holds every default rule, so an override changes one channel."""
    from omegaconf import OmegaConf

    from jaxcur.config.hydra import schema

    node = OmegaConf.merge(schema(PerceptionConfig), {"rules": {"red": {"L": [60, 250]}}})
    config = from_mapping(PerceptionConfig, OmegaConf.to_container(node), "perception")
    assert config.rules["red"] == ColourRule(
        L=(60, 250), a=perception.DEFAULT_RULES["red"].a, b=perception.DEFAULT_RULES["red"].b
    )
    assert config.rules["blue"] == perception.DEFAULT_RULES["blue"]


@pytest.mark.parametrize(
    ("image", "named"),
    [
        (np.zeros((480, 640), np.uint8), "shape"),
        (np.zeros((640, 480, 3), np.uint8), "shape"),
        (np.zeros((480, 640, 3), np.float32), "dtype"),
        ([[0]], "numpy array"),
    ],
)
def test_bad_image_is_rejected(image: object, named: str) -> None:
    with pytest.raises(ValueError, match=named):
        detect(image)


# ----- single blocks at known poses ----------------------------------------------------------
@pytest.mark.parametrize("yaw_deg", [0.0, 17.0, 44.5, 45.5, 71.0, 89.6, -30.0, 133.0])
def test_one_block_centroid_and_angle(sim: Sim, yaw_deg: float) -> None:
    park(sim)
    sim.set_block("green", 0.07, -0.05, BLOCK_SIZE / 2, math.radians(yaw_deg))
    found = detect(sim.render())
    assert set(found) == {"green"}
    truth = scenes.visible_truth(sim, 1)["green"]
    d = found["green"]
    assert np.hypot(*np.subtract(d.centroid, truth[0])) < 0.5
    assert 0.0 <= d.angle_deg < 90.0
    assert scenes.angle_error_deg(d.angle_deg, yaw_deg % 90) < 1.5
    assert abs(d.area - truth[1]) < 0.15 * truth[1]
    assert d.mask.shape == (480, 640) and d.mask.dtype == bool and d.mask.sum() == d.area
    assert d.corners.shape == (4, 2)
    edge = d.corners[1] - d.corners[0]  # the first edge runs along angle_deg
    assert scenes.angle_error_deg(math.degrees(math.atan2(-edge[1], edge[0])), d.angle_deg) < 1e-6
    # the rectangle's centre is the face's centre, its sides about the face's: 25 mm seen
    # from 1.175 m at ~1200 px focal length, 25.5 px
    assert np.hypot(*(d.corners.mean(axis=0) - d.centroid)) < 0.5
    sides = np.linalg.norm(np.diff(d.corners, axis=0, append=d.corners[:1]), axis=1)
    assert np.all(np.abs(sides - 25.5) < 2.0), sides


def test_nothing_is_detected_on_the_empty_table_or_the_checkerboard(sim: Sim) -> None:
    park(sim)
    assert detect(sim.render()) == {}
    sim.show_board(0.0, 0.0, 0.001)
    try:
        assert detect(sim.render()) == {}
        sim.set_block("yellow", 0.03, 0.01, 0.0025 + BLOCK_SIZE / 2, 0.3)  # on the board
        found = detect(sim.render())
        assert set(found) == {"yellow"}
        truth = scenes.visible_truth(sim, 1)["yellow"]
        assert np.hypot(*np.subtract(found["yellow"].centroid, truth[0])) < 0.5
    finally:
        sim.hide_board()


@pytest.mark.parametrize("light", [0.7, 1.0, 1.3])
def test_every_colour_under_light_changes_and_noise(light: float) -> None:
    world = Sim(SimConfig(image_noise=8.0))
    try:
        for i, colour in enumerate(world.colours):  # a row, corner to corner of the view
            x, y = -0.17 + 0.113 * i, 0.13 - 0.087 * i
            world.set_block(colour, x, y, BLOCK_SIZE / 2 + 0.025 * (i % 2), 0.2 * i)
        world.set_lighting(light)
        camera = SimCamera(world, seed=2)
        truth = scenes.visible_truth(world, 1)
        for _ in range(3):
            found = detect(camera.snapshot())
            assert set(found) == set(world.colours)
            for colour, d in found.items():
                assert np.hypot(*np.subtract(d.centroid, truth[colour][0])) < 1.0
                yaw = world.block_pose(colour).yaw
                assert scenes.angle_error_deg(d.angle_deg, scenes.true_angle_deg(yaw)) < 3.0
    finally:
        world.close()


def test_a_sliver_under_a_block_is_not_detected_below_min_area(sim: Sim) -> None:
    park(sim)
    sim.set_block("red", 0.0, 0.0, BLOCK_SIZE / 2, 0.0)
    sim.set_block("blue", 0.002, 0.0, 1.5 * BLOCK_SIZE, 0.0)  # 2 mm off: a 2x25 px sliver
    found = detect(sim.render())
    assert set(found) == {"blue"}
    sim.set_block("blue", 0.009, 0.0, 1.5 * BLOCK_SIZE, 0.0)  # 9 mm: a 9x25 px strip
    found = detect(sim.render())
    assert set(found) == {"red", "blue"}
    assert scenes.angle_error_deg(found["red"].angle_deg, 0.0) < 1.5


# ----- random scenes (the acceptance test) -------------------------------------------
def run_scenes(config: SimConfig, n: int, seed: int) -> dict:
    """Renders n random scenes and scores perception on each; returns the worst numbers."""
    world = Sim(config)
    camera = SimCamera(world, seed=seed + 1)
    rng = np.random.default_rng(seed)
    out = {"visible": 0, "missed": [], "false": [], "centroid": 0.0, "angle": 0.0}
    out.update(stacks=0, touching=0)
    try:
        for k in range(n):
            layout = scenes.random_scene(world, rng)
            out["stacks"] += sum(len(s) > 1 for s in layout.stacks)
            out["touching"] += len(layout.touching)
            found = detect(camera.snapshot())
            yaws = {c: p.yaw for c, p in world.block_poses().items()}
            frame = scenes.score(found, scenes.visible_truth(world, 1), yaws)
            out["visible"] += len(frame.visible)
            out["missed"] += [(k, c) for c in frame.missed]
            out["false"] += [(k, c) for c in frame.false]
            out["centroid"] = max(out["centroid"], *frame.centroid_px.values(), 0.0)
            out["angle"] = max(out["angle"], *frame.angle_deg.values(), 0.0)
    finally:
        world.close()
    return out


@pytest.mark.parametrize("config", [SimConfig(), NOISY], ids=["clean", "noise"])
def test_fifty_random_scenes(config: SimConfig) -> None:
    """Every visible block detected with the right colour, centroid within 2 px and
    orientation within 5° of the truth, no false detections; clean and with noise."""
    result = run_scenes(config, 50, seed=0)
    assert result["stacks"] >= 10 and result["touching"] >= 10  # the scenes have both
    assert result["visible"] >= 150
    assert result["missed"] == []
    assert result["false"] == []
    assert result["centroid"] < 2.0
    assert result["angle"] < 5.0


# ----- the random scenes themselves ----------------------------------------------------------
def test_random_scenes_are_as_described(sim: Sim) -> None:
    rng = np.random.default_rng(7)
    kinds = set()
    for _ in range(20):
        layout = scenes.random_scene(sim, rng)
        poses = sim.block_poses()
        assert sorted(c for s in layout.stacks for c in s) == sorted(sim.colours)
        for stack in layout.stacks:
            assert 1 <= len(stack) <= scenes.MAX_HEIGHT
            kinds.add("stack" if len(stack) > 1 else "single")
            for level, colour in enumerate(stack):
                p = poses[colour]
                assert p.upright
                assert abs(p.position[0]) <= scenes.HALF_X and abs(p.position[1]) <= scenes.HALF_Y
                assert abs(p.position[2] - (level + 0.5) * BLOCK_SIZE) < 0.001
                assert layout.level(colour) == level
                assert layout.top_height(colour) == pytest.approx((level + 1) * BLOCK_SIZE)
                assert layout.below(colour) == stack[:level]
                if level:
                    offset = p.position[:2] - poses[stack[level - 1]].position[:2]
                    assert np.linalg.norm(offset) <= scenes.MAX_OFFSET + 0.001
        assert set(layout.tops) == {s[-1] for s in layout.stacks}
        for group in layout.touching:
            kinds.add("touching")
            assert all(layout.level(c) == 0 for c in group)
            yaws = [poses[c].yaw for c in group]
            assert (
                max(scenes.angle_error_deg(math.degrees(y), math.degrees(yaws[0])) for y in yaws)
                < 1
            )
            gaps = [
                min(np.linalg.norm(poses[a].position - poses[b].position) for b in group if b != a)
                for a in group
            ]  # the nearest neighbour: side by side, 0 to 0.5 mm apart (+ settling)
            assert all(
                BLOCK_SIZE - 0.0005 <= g <= BLOCK_SIZE + scenes.MAX_GAP + 0.001 for g in gaps
            )
    assert kinds == {"single", "stack", "touching"}


def test_random_scene_is_reproducible() -> None:
    out = []
    for _ in range(2):
        world = Sim(SimConfig())
        layout = scenes.random_scene(world, np.random.default_rng(3))
        out.append((layout, {c: p.position for c, p in world.block_poses().items()}))
        world.close()
    assert out[0][0] == out[1][0]
    for colour in out[0][1]:
        np.testing.assert_allclose(out[0][1][colour], out[1][1][colour], atol=1e-9)


def test_layout_names_unknown_colours() -> None:
    layout = scenes.Layout(stacks=(("red", "blue"), ("green",)))
    assert layout.tops == ("blue", "green")
    with pytest.raises(KeyError, match="purple"):
        layout.level("purple")


def test_visible_truth_and_score_definitions(sim: Sim) -> None:
    park(sim)
    sim.set_block("red", 0.0, 0.0, BLOCK_SIZE / 2, 0.0)
    sim.set_block("blue", 0.003, 0.0, 1.5 * BLOCK_SIZE, 0.0)  # red: a 3 x 25 px sliver
    every = scenes.visible_truth(sim, 1)
    assert set(every) == {"red", "blue"}
    assert 60 <= every["red"][1] < scenes.VISIBLE_PIXELS / 2 <= every["blue"][1]
    assert set(scenes.visible_truth(sim, scenes.VISIBLE_PIXELS)) == {"blue"}
    yaws = {c: 0.0 for c in sim.colours}
    found = detect(sim.render())
    fake = dict(found, red=found["blue"])  # red "detected" though it barely shows: false
    frame = scenes.score(fake, every, yaws)
    assert frame.visible == ("blue",) and frame.missed == () and frame.false == ("red",)
    frame = scenes.score({}, every, yaws)
    assert frame.missed == ("blue",) and frame.false == ()
