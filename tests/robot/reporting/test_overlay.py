"""The debugging overlay: draws on a copy, where the detections and the placement are."""

import dataclasses

import numpy as np

from jaxcur.robot.geometry import IMAGE_HW
from jaxcur.robot.pipeline.attention import BIT_OFFSETS, FIELD, SHIFT, Surface, search
from jaxcur.robot.reporting.overlay import draw_overlay


@dataclasses.dataclass
class FakeDetection:
    colour: str
    centroid: tuple[float, float]
    angle_deg: float
    corners: np.ndarray


def frame() -> np.ndarray:
    rng = np.random.default_rng(0)
    return rng.integers(90, 110, (*IMAGE_HW, 3), dtype=np.uint8)  # a grey, noisy table


def block_surface() -> Surface:
    mask = np.zeros(IMAGE_HW, dtype=bool)
    mask[200:226, 300:326] = True
    return Surface(1, mask, mask)


def changed(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a != b).any(axis=-1)


def test_overlay_draws_on_a_copy_of_the_same_shape():
    image = frame()
    before = image.copy()
    surfaces = [block_surface()]
    placement = search([(1, 4)], surfaces)
    detection = FakeDetection(
        "red",
        (312.5, 212.5),
        0.0,
        np.array([[300.0, 200.0], [325.0, 200.0], [325.0, 225.0], [300.0, 225.0]]),
    )
    out = draw_overlay(image, [detection], placement, surfaces, label="step 3")
    assert out.shape == image.shape and out.dtype == np.uint8
    assert out is not image
    np.testing.assert_array_equal(image, before)
    assert changed(out, image).any()


def test_nothing_to_draw_gives_an_equal_copy():
    image = frame()
    out = draw_overlay(image)
    assert out is not image
    np.testing.assert_array_equal(out, image)


def test_placement_draws_its_field_and_feature_points():
    image = frame()
    surfaces = [block_surface()]
    placement = search([(1, 4)], surfaces)
    out = draw_overlay(image, placement=placement, surfaces=surfaces)
    u, v = placement.point
    half = FIELD // 2
    diff = changed(out, image)
    assert diff[v - half, u - half : u - half + FIELD].all()  # the field's top side
    assert diff[v - half : v - half + FIELD, u - half + FIELD - 1].all()  # its right side
    assert diff[v, u] and diff[v - SHIFT, u] and diff[v, u + SHIFT]  # feature points
    on, off = (0, 255, 0), (255, 0, 0)
    for (du, dv), bit in zip(BIT_OFFSETS, placement.bits, strict=True):
        assert tuple(out[v + dv * SHIFT, u + du * SHIFT]) == (on if bit else off)
    near = np.zeros_like(diff)  # the field, and the text line just above it
    near[v - half - 25 : v - half + FIELD + 2, u - half - 2 : u - half + 200] = True
    assert not diff[~near].any()


def test_detection_is_drawn_where_its_rectangle_is():
    image = frame()
    corners = np.array([[100.0, 100.0], [140.0, 100.0], [140.0, 140.0], [100.0, 140.0]])
    out = draw_overlay(image, [FakeDetection("blue", (120.0, 120.0), 0.0, corners)])
    diff = changed(out, image)
    assert diff[100, 110:130].all() and diff[110:130, 140].all()  # two edges
    assert diff[120, 120]  # the centroid
    assert not diff[300:, 300:].any()


def test_label_is_drawn_at_the_top():
    image = frame()
    diff = changed(draw_overlay(image, label="hello"), image)
    assert diff[:30, :100].any() and not diff[60:].any()


def test_the_heading_line_runs_along_the_detected_edge():
    # angle_deg is counter-clockwise on screen (+u towards -v), as perception measures it
    image = np.zeros((*IMAGE_HW, 3), dtype=np.uint8)
    u, v, angle = 320.0, 240.0, np.deg2rad(30.0)
    detection = FakeDetection("red", (u, v), 30.0, np.full((4, 2), [u, v]))
    out = changed(draw_overlay(image, [detection]), image)
    along = (round(u + 9 * np.cos(angle)), round(v - 9 * np.sin(angle)))
    mirrored = (round(u + 9 * np.cos(angle)), round(v + 9 * np.sin(angle)))
    assert out[along[1], along[0]] and not out[mirrored[1], mirrored[0]]


def test_the_play_area_is_outlined() -> None:
    """`area`: a thin white outline through the corners, nothing drawn inside it."""
    image = np.zeros((480, 640, 3), np.uint8)
    corners = np.array([[100.0, 100.0], [300.0, 100.0], [300.0, 200.0], [100.0, 200.0]])
    out = draw_overlay(image, area=corners)
    assert (out[100, 200] > 200).all() and (out[150, 300] > 200).all()  # on two edges
    assert not out[150, 200].any() and not out[300, 400].any()  # inside, outside
