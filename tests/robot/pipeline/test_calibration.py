"""Camera calibration (paper §III-A "Motor"): pixel <-> table from checkerboard images.

Fitted on `calibrate_sim`'s views (the board on the table and on a 75 mm riser), checked on
board corners rendered at other positions and heights, and on the top-face centres of blocks
at known poses, which the fit never saw.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from jaxcur.robot.backends.sim import Sim, SimCamera, SimConfig, calibrate_sim
from jaxcur.robot.geometry import BLOCK_SIZE, board_corners
from jaxcur.robot.pipeline import calibration as calib
from jaxcur.robot.pipeline import perception
from jaxcur.robot.pipeline.calibration import Calibration, CalibrationError, calibrate
from jaxcur.robot.simtools.scenes import angle_error_deg

TOLERANCE = 0.002  # metres: the bound
CHECK_POSITIONS = [(0.1, 0.08), (-0.1, 0.07), (0.09, -0.08), (-0.05, -0.09), (0.03, 0.02)]
BOARD_THICKNESS = 0.0014  # board_corners(x, y, z) are this far above the board's origin z


def park(sim: Sim) -> None:
    for i, colour in enumerate(sim.colours):
        sim.set_block(colour, 0.45, -0.3 + 0.05 * i, BLOCK_SIZE / 2)


@pytest.fixture(scope="module", params=["clean", "noise"])
def rig(request: pytest.FixtureRequest) -> tuple[Sim, SimCamera, Calibration]:
    noisy = request.param == "noise"
    config = SimConfig(image_noise=8.0, light_jitter=0.3) if noisy else SimConfig()
    sim = Sim(config)
    camera = SimCamera(sim, seed=1)
    yield sim, camera, calibrate_sim(sim, camera)
    sim.close()


def corner_pixels(image: np.ndarray) -> np.ndarray:
    found = calib.find_board(image)
    assert found is not None
    return calib._order_corners(found, calib.PATTERN, np.array([1.0, 0.0]))


@pytest.mark.parametrize("surface", [0.0024, 0.025, 0.05, 0.075, 0.1])
def test_board_corners_elsewhere(rig: tuple, surface: float) -> None:
    """At the table (the board lying on it: its corners 2.4 mm up) and at stack tops."""
    sim, camera, cal = rig
    park(sim)
    try:
        for x, y in CHECK_POSITIONS:
            sim.show_board(x, y, surface - BOARD_THICKNESS)
            truth = board_corners(x, y, surface - BOARD_THICKNESS)
            pixels = corner_pixels(camera.snapshot())
            err = np.linalg.norm(cal.pixel_to_table(pixels, truth[:, 2]) - truth[:, :2], axis=1)
            assert err.max() < TOLERANCE, (x, y, err.max())
            assert np.linalg.norm(cal.table_to_pixel(truth) - pixels, axis=1).max() < 1.0
    finally:
        sim.hide_board()


@pytest.mark.parametrize("height", [1, 2, 3])
def test_block_top_centres(rig: tuple, height: int) -> None:
    """The detected centroid of a block's top face, mapped at its top height, is the block's
    true xy; and its detected angle, converted, is its true yaw (mod 90°)."""
    sim, camera, cal = rig
    park(sim)
    spots = [(-0.16, 0.12), (0.16, 0.12), (-0.16, -0.12), (0.16, -0.12)]
    extra = [(0.0, 0.0), (0.07, -0.03), (-0.05, 0.06), (0.12, 0.01)]
    for layout in (spots, extra):
        for i, (colour, (x, y)) in enumerate(zip(sim.colours, layout, strict=True)):
            sim.set_block(colour, x, y, (height - 0.5) * BLOCK_SIZE, 0.25 * i + 0.1)
        found = perception.detect(camera.snapshot())
        assert set(found) == set(sim.colours)
        for colour, d in found.items():
            pose = sim.block_pose(colour)
            xy = cal.pixel_to_table(d.centroid, height * BLOCK_SIZE)
            assert np.linalg.norm(xy - pose.position[:2]) < TOLERANCE, colour
            yaw = cal.image_angle_to_yaw(d.centroid, d.angle_deg, height * BLOCK_SIZE)
            assert angle_error_deg(math.degrees(yaw), math.degrees(pose.yaw)) < 3.0, colour
            top = [*pose.position[:2], height * BLOCK_SIZE]
            angle = cal.yaw_to_image_angle(top, pose.yaw)
            assert angle_error_deg(angle, math.degrees(pose.yaw)) < 0.5


def test_round_trips(rig: tuple) -> None:
    _, _, cal = rig
    rng = np.random.default_rng(0)
    xyz = np.column_stack(
        [rng.uniform(-0.2, 0.2, 100), rng.uniform(-0.15, 0.15, 100), rng.uniform(0, 0.1, 100)]
    )
    uv = cal.table_to_pixel(xyz)
    assert uv.shape == (100, 2)
    np.testing.assert_allclose(cal.pixel_to_table(uv, xyz[:, 2]), xyz[:, :2], atol=1e-8)
    pixels = rng.uniform([0, 0], [639, 479], (50, 2))
    on_table = cal.pixel_to_table(pixels, 0.05)
    back = cal.table_to_pixel(np.column_stack([on_table, np.full(50, 0.05)]))
    np.testing.assert_allclose(back, pixels, atol=1e-6)
    # single points, and a scalar height broadcast over points
    assert cal.table_to_pixel(xyz[0]).shape == (2,)
    assert cal.pixel_to_table(uv[0], xyz[0, 2]).shape == (2,)
    # the camera is about 1.2 m above the middle of the table (never read from the sim)
    assert abs(cal.centre[0]) < 0.01 and abs(cal.centre[1]) < 0.01
    assert 1.1 < cal.centre[2] < 1.3


def test_json_round_trip(rig: tuple, tmp_path) -> None:
    _, _, cal = rig
    path = tmp_path / "calibration.json"
    text = cal.to_json(path)
    raw = json.loads(path.read_text())
    assert raw["format"] == calib.FORMAT and raw["heights"] == list(cal.heights)
    for loaded in (
        Calibration.from_json(path),
        Calibration.from_json(str(path)),
        Calibration.from_json(text),
    ):
        np.testing.assert_array_equal(loaded.homographies, cal.homographies)
        assert loaded.heights == cal.heights and loaded.rms_mm == cal.rms_mm
        uv = np.array([[10.0, 20.0], [600.0, 400.0]])
        np.testing.assert_array_equal(loaded.pixel_to_table(uv, 0.03), cal.pixel_to_table(uv, 0.03))
    with pytest.raises(CalibrationError, match="format"):
        Calibration.from_json('{"heights": [0, 1]}')
    with pytest.raises(CalibrationError, match="JSON"):
        Calibration.from_json("{not json")


def test_calibrate_sim_leaves_the_scene_as_it_was() -> None:
    sim = Sim(SimConfig())
    sim.set_block("red", 0.05, 0.02, BLOCK_SIZE / 2, 0.3)
    before = {c: p.position.copy() for c, p in sim.block_poses().items()}
    image = sim.render()
    cal = calibrate_sim(sim)
    assert cal.rms_mm < 0.5
    for colour, position in before.items():
        np.testing.assert_array_equal(sim.block_pose(colour).position, position)
    np.testing.assert_array_equal(sim.render(), image)  # and the board is hidden again
    sim.close()


def test_a_view_without_the_board_is_named() -> None:
    sim = Sim(SimConfig())
    park(sim)
    sim.show_board(0.0, 0.0, 0.001)
    with_board = (sim.render(), board_corners(0.0, 0.0, 0.001))
    sim.hide_board()
    without = (sim.render(), board_corners(0.0, 0.0, 0.076))
    sim.close()
    with pytest.raises(CalibrationError, match="view 1: checkerboard with 7x5 inner corners"):
        calibrate([with_board, without])
    with pytest.raises(CalibrationError, match="two or more heights"):
        calibrate([with_board, with_board])
    with pytest.raises(CalibrationError, match=r"view 0: corners_table has shape \(3, 3\)"):
        calibrate([(with_board[0], np.zeros((3, 3)))])
    with pytest.raises(CalibrationError, match="view 0: image: expected shape"):
        calibrate([(with_board[0][:, :, 0], with_board[1])])


def test_corner_order_does_not_depend_on_the_detector() -> None:
    """A half-turned detection (the board looks the same) is put back in table order."""
    grid = np.stack(np.meshgrid(np.arange(7) * 20.0, -np.arange(5) * 20.0), axis=-1)
    table_order = grid.reshape(-1, 2) + np.array(
        [100.0, 300.0]
    )  # rows along +u, next row up the screen
    for seen in (table_order, table_order[::-1], table_order.reshape(5, 7, 2)[::-1].reshape(-1, 2)):
        ordered = calib._order_corners(seen, (7, 5), np.array([1.0, 0.0]))
        np.testing.assert_array_equal(ordered, table_order)
