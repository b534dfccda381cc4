"""Block detection in the overhead image (paper §III-A "Perception").

The paper's pipeline, step by step: the RGB frame is converted to L*a*b*, thresholded into
one binary image per block colour through that colour's rule set, small holes are filled,
and the largest connected component of each binary image is taken as the block. The output
is each visible block's centroid and orientation in pixel coordinates.

Conventions. Pixel points are (u, v) = (column, row) floats with pixel centres at integers
(OpenCV's convention), u to the right and v down the image. L*a*b* values are OpenCV's
8-bit encoding of `cv2.COLOR_RGB2LAB`: L = 255 L*/100, a = a* + 128, b = b* + 128, so the
grey table, the white and black checkerboard squares all sit near a = b = 128.

Orientation. A cube's top face is a square, so its orientation is defined modulo 90°.
`Detection.angle_deg` is the direction of the component's edges (their mean direction
modulo 90°, steadier than cv2.minAreaRect's angle, see `_edge_angle`), measured
*counter-clockwise as seen on the screen*, i.e. from +u towards -v, reduced to [0, 90).
Image v points opposite to table y, so for an overhead camera whose +u is table +x and
whose -v is table +y (the stand-in's camera, and the rig's set-up) the angle is the
block's table yaw modulo 90°: `yaw = radians(angle_deg) (mod pi/2)`. For any other
mounting, `Calibration.image_angle_to_yaw` converts it exactly through the calibration.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import cv2
import numpy as np

from jaxcur.config import from_mapping
from jaxcur.core.checks import fail, is_int
from jaxcur.robot.geometry import IMAGE_SHAPE

CHANNELS = ("L", "a", "b")


@dataclasses.dataclass(frozen=True)
class ColourRule:
    """One colour's rule set: an inclusive range per 8-bit L*a*b* channel (0..255)."""

    L: tuple[int, int] = (0, 255)
    a: tuple[int, int] = (0, 255)
    b: tuple[int, int] = (0, 255)

    def check(self, key: str) -> None:
        """Raises `ConfigError` naming `key.<channel>` unless each range is 0 <= lo <= hi <= 255."""
        for channel in CHANNELS:
            value = getattr(self, channel)
            ok = (
                isinstance(value, (tuple, list))
                and len(value) == 2
                and all(is_int(v) for v in value)
                and 0 <= value[0] <= value[1] <= 255
            )
            if not ok:
                fail(
                    f"{key}.{channel}",
                    value,
                    "expected a range [lo, hi] of integers with 0 <= lo <= hi <= 255",
                )

    @property
    def lower(self) -> np.ndarray:
        return np.array([self.L[0], self.a[0], self.b[0]], dtype=np.uint8)

    @property
    def upper(self) -> np.ndarray:
        return np.array([self.L[1], self.a[1], self.b[1]], dtype=np.uint8)


# The default rule sets, for the stand-in's four block colours. Measured on its renders (top
# faces at light intensity 0.7 / 1.0 / 1.3, medians; noise std 8 spreads each channel by
# about 3-5 (a, b) and 4-8 (L) levels, 1 sigma):
#   red    top L 92/119/140   a 183/195/204  b 169/179/187    side (ambient only) L 23 a 150 b 139
#   green  top L 119/152/183  a 81/70/60     b 166/176/184    side L 35 a 107 b 142
#   blue   top L 70/91/109    a 165/173/179  b 62/48/37       side L 16 a 139 b 102
#   yellow top L 168/212/245  a 127/126/108  b 194/209/218    side L 55 a 127 b 155
#   table  L 131/166/200, a 127, b 131; board white L 244, black L 9, both a = b = 128.
# Each rule keeps the chroma (a, b) box of its colour, at least 4-5 sigma of noise from the
# table's neutral grey and from the other colours (the tightest pair: green a <= 95 against
# yellow a >= 97, yellow's a dropping to 108 when its red channel clips in bright light), and
# a lower L bound that rejects the dark side faces (lit by ambient light only) yet keeps the
# top faces at 70% light: the side faces of a colour have the same hue as its top, at a
# third of the brightness, so only L tells them apart.
DEFAULT_RULES: dict[str, ColourRule] = {
    "red": ColourRule(L=(55, 255), a=(162, 255), b=(135, 255)),
    "green": ColourRule(L=(75, 255), a=(0, 95), b=(135, 255)),
    "blue": ColourRule(L=(42, 255), a=(130, 255), b=(0, 92)),
    "yellow": ColourRule(L=(120, 255), a=(97, 160), b=(170, 255)),
}


@dataclasses.dataclass(frozen=True)
class PerceptionConfig:
    """Perception settings (paper §III-A): colour rules, hole filling and the minimum area.

    rules: colour -> `ColourRule`, thresholds in 8-bit L*a*b*; a rule given as a mapping
        {L, a, b} (a config file's) is built into one (a channel left out: 0..255). Given
        rules replace the defaults; Hydra's schema holds the defaults, so an override such
        as perception.rules.red.L=[60,255] changes one channel and `~perception.rules.red`
        drops a colour.
    close_size: side of the square kernel of a morphological closing applied to each binary
        image (odd; 1 = none): it joins pixels split off by noise and fills one-pixel gaps.
    max_hole_area: enclosed holes of the kept component up to this many pixels are filled
        (flood fill of the background inside it; 0 = none).
    min_area: a component smaller than this (pixels, after filling) is not a block.
    """

    rules: dict[str, ColourRule] = dataclasses.field(default_factory=lambda: dict(DEFAULT_RULES))
    close_size: int = 3
    max_hole_area: int = 60
    min_area: int = 150

    def __post_init__(self) -> None:
        if not isinstance(self.rules, Mapping) or not self.rules:
            fail("perception.rules", self.rules, "expected a non-empty mapping colour -> rule")
        rules = {}
        for colour, rule in self.rules.items():
            key = f"perception.rules.{colour}"
            if not isinstance(colour, str) or not colour:
                fail("perception.rules", colour, "expected colour names to be non-empty strings")
            if isinstance(rule, Mapping):
                rule = from_mapping(ColourRule, rule, key)
            if not isinstance(rule, ColourRule):
                fail(key, rule, "expected a ColourRule or a mapping {L, a, b} of ranges")
            rule.check(key)
            rules[colour] = rule
        object.__setattr__(self, "rules", rules)
        if not is_int(self.close_size) or self.close_size < 1 or self.close_size % 2 == 0:
            fail("perception.close_size", self.close_size, "expected an odd integer >= 1")
        if not is_int(self.max_hole_area) or self.max_hole_area < 0:
            fail("perception.max_hole_area", self.max_hole_area, "expected an integer >= 0")
        if not is_int(self.min_area) or self.min_area < 1:
            fail("perception.min_area", self.min_area, "expected an integer >= 1")


@dataclasses.dataclass(frozen=True, eq=False)
class Detection:
    """One detected block, in pixel coordinates (see the module docstring for conventions).

    colour: the rule that matched. centroid: (u, v) mean of the component's pixels.
    angle_deg: edge direction in [0, 90), counter-clockwise on screen (+u towards -v).
    area: pixels in the component (holes filled). corners: (4, 2) float (u, v) corners of
    the smallest rectangle at `angle_deg` around it (through the centres of its boundary
    pixels; corners[0] -> corners[1] runs along the angle). mask: bool image of the
    component, shape (480, 640).
    """

    colour: str
    centroid: tuple[float, float]
    angle_deg: float
    area: int
    corners: np.ndarray
    mask: np.ndarray


def check_image(image: Any) -> np.ndarray:
    """Returns the frame as an array, or raises ValueError saying what is wrong with it."""
    if not isinstance(image, np.ndarray):
        raise ValueError(f"image: expected a numpy array, got {type(image).__name__}")
    if image.shape != IMAGE_SHAPE:
        raise ValueError(f"image: expected shape {IMAGE_SHAPE} (RGB), got {image.shape}")
    if image.dtype != np.uint8:
        raise ValueError(f"image: expected dtype uint8, got {image.dtype}")
    return image


def to_lab(image: np.ndarray) -> np.ndarray:
    """The RGB frame in OpenCV's 8-bit L*a*b* (the paper's "L.A.B color space conversion")."""
    return cv2.cvtColor(check_image(image), cv2.COLOR_RGB2LAB)


def _fill_holes(mask: np.ndarray, max_hole_area: int) -> np.ndarray:
    """Fills the background regions enclosed by `mask` of at most `max_hole_area` pixels."""
    if max_hole_area <= 0:
        return mask
    padded = np.pad(~mask, 1, constant_values=True).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(padded, connectivity=4)
    if n <= 2:  # the outside and nothing else: no holes
        return mask
    small = stats[:, cv2.CC_STAT_AREA] <= max_hole_area
    small[labels[0, 0]] = False  # the outside (touches the padding)
    holes = small[labels[1:-1, 1:-1].astype(np.intp)]
    return mask | holes


EDGE_CHORD = 8  # pixels between the two ends of each chord along the outline (`_edge_angle`)


def _edge_angle(outline: np.ndarray) -> float:
    """The component's edge direction modulo 90°, counter-clockwise on screen, in [0, 90).

    The mean direction of the chords between outline points `EDGE_CHORD` apart, averaged
    with each angle multiplied by 4 (so that the four sides of a square, 90° apart, agree).
    On a 25-pixel face this is within ~1° of the true yaw where the angle of cv2.minAreaRect,
    fixed by a few hull vertices of the staircase outline, is off by up to ~3°, and on a
    sliver of a face peeking out from under a block by up to 45°.
    """
    if len(outline) < 2 * EDGE_CHORD:  # too small for chords: the min-area rectangle's edge
        corners = cv2.boxPoints(cv2.minAreaRect(outline.astype(np.float32)))
        du, dv = corners[1] - corners[0]
        return float(math.degrees(math.atan2(-dv, du)) % 90.0) % 90.0
    chords = np.roll(outline, -EDGE_CHORD, axis=0) - outline
    theta = np.arctan2(-chords[:, 1], chords[:, 0])
    mean = np.exp(4j * theta).sum()
    return float(math.degrees(np.angle(mean) / 4.0) % 90.0) % 90.0


def _box(outline: np.ndarray, angle_deg: float) -> np.ndarray:
    """The smallest rectangle with an edge at `angle_deg` around the outline: (4, 2) corners,
    the first edge (corners[0] -> corners[1]) along the angle."""
    a = math.radians(angle_deg)
    e1 = np.array([math.cos(a), -math.sin(a)])  # along the angle, on screen
    e2 = np.array([math.sin(a), math.cos(a)])  # e1 turned clockwise on screen
    s, t = outline @ e1, outline @ e2
    (s0, s1), (t0, t1) = (s.min(), s.max()), (t.min(), t.max())
    return np.array([s0 * e1 + t0 * e2, s1 * e1 + t0 * e2, s1 * e1 + t1 * e2, s0 * e1 + t1 * e2])


def detect_in_lab(lab: np.ndarray, config: PerceptionConfig) -> dict[str, Detection]:
    """`detect` on a frame already converted by `to_lab`."""
    kernel = (
        cv2.getStructuringElement(cv2.MORPH_RECT, (config.close_size, config.close_size))
        if config.close_size > 1
        else None
    )
    pad = config.close_size // 2 + 1
    height, width = lab.shape[:2]
    found: dict[str, Detection] = {}
    for colour, rule in config.rules.items():
        binary = cv2.inRange(lab, rule.lower, rule.upper)
        # Work inside the bounding box of the rule's pixels (padded for the closing): the
        # same result as on the whole frame, at a fraction of the cost.
        bx, by, bw, bh = cv2.boundingRect(binary)
        if bw == 0:
            continue
        x0, y0 = max(bx - pad, 0), max(by - pad, 0)
        x1, y1 = min(bx + bw + pad, width), min(by + bh + pad, height)
        binary = binary[y0:y1, x0:x1]
        if kernel is not None:
            binary = cv2.morphologyEx(binary, cv2.MORPH_CLOSE, kernel)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
        if n <= 1:
            continue
        k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))  # the largest component
        x, y, w, h = (int(s) for s in stats[k, :4])
        labels = labels[y : y + h, x : x + w]
        x, y = x + x0, y + y0
        roi = _fill_holes(labels == k, config.max_hole_area)
        area = int(roi.sum())
        if area < config.min_area:
            continue
        rows, cols = np.nonzero(roi)
        centroid = (float(cols.mean() + x), float(rows.mean() + y))
        contours, _ = cv2.findContours(
            roi.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE
        )
        outline = max(contours, key=len).reshape(-1, 2) + np.array([x, y], dtype=float)
        angle = _edge_angle(outline)
        mask = np.zeros(lab.shape[:2], dtype=bool)
        mask[y : y + h, x : x + w] = roi
        found[colour] = Detection(
            colour=colour,
            centroid=centroid,
            angle_deg=angle,
            area=area,
            corners=_box(outline, angle),
            mask=mask,
        )
    return found


def detect(image: np.ndarray, config: PerceptionConfig | None = None) -> dict[str, Detection]:
    """The visible blocks in an RGB uint8 frame (480, 640, 3), keyed by colour (paper §III-A).

    L*a*b* conversion, one binary image per colour rule, a closing, the largest connected
    component, its small enclosed holes filled; kept if its area is at least `min_area`;
    its centroid is the mean of its pixels, its orientation that of its outline's edges.
    Blocks not visible are absent. Raises ValueError on a frame of the wrong shape or dtype.
    (Filling holes after picking the component, inside its bounding box, gives the paper's
    order's result for that component at a fraction of the cost.)
    """
    return detect_in_lab(to_lab(image), config or PerceptionConfig())
