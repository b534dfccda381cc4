"""A debugging overlay of what perception and attention saw (paper Figs. 3-4, §III-A).

Draws detected blocks, and for a placement its receptive field, the convex hull of the block
pixels beneath inside the field, and the five feature points coloured by their bits.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import cv2
import numpy as np

from jaxcur.robot.pipeline.attention import (
    BIT_OFFSETS,
    FIELD,
    SHIFT,
    Placement,
    Surface,
    field_hull,
    field_window,
)

# RGB colours (the frame is RGB).
_NAMED = {
    "red": (255, 40, 40),
    "green": (40, 200, 40),
    "blue": (60, 90, 255),
    "yellow": (255, 230, 0),
    "black": (20, 20, 20),
    "white": (255, 255, 255),
    "orange": (255, 140, 0),
}
_FIELD_COLOUR = (0, 255, 255)
_HULL_COLOUR = (255, 0, 255)  # the pink hull of Fig. 3
_ON, _OFF = (0, 255, 0), (255, 0, 0)
_TEXT = (255, 255, 255)
_FONT = cv2.FONT_HERSHEY_SIMPLEX


class Detection(Protocol):
    """What the overlay needs of one perceived block (§III-A Perception); read-only, so a
    frozen dataclass (`perception.Detection`) matches it."""

    @property
    def colour(self) -> str: ...

    @property
    def centroid(self) -> tuple[float, float]: ...  # (u, v) pixels

    @property
    def angle_deg(self) -> float: ...

    @property
    def corners(self) -> np.ndarray: ...  # [4, 2] float (u, v), the minimum-area rectangle


_AREA_COLOUR = (255, 255, 255)  # the play area's outline


def _text(image: np.ndarray, text: str, origin: tuple[int, int], colour=_TEXT) -> None:
    """Text with a dark outline, readable on any background."""
    u, v = origin
    for du, dv in ((-1, 0), (1, 0), (0, -1), (0, 1)):  # a thick stroke advances wider
        cv2.putText(image, text, (u + du, v + dv), _FONT, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(image, text, origin, _FONT, 0.45, colour, 1, cv2.LINE_AA)


def _draw_detection(image: np.ndarray, detection: Detection) -> None:
    colour = _NAMED.get(detection.colour.lower(), _TEXT)
    corners = np.round(np.asarray(detection.corners, dtype=float)).astype(np.int32)
    cv2.polylines(image, [corners.reshape(-1, 1, 2)], True, colour, 2, cv2.LINE_AA)
    u, v = (round(c) for c in detection.centroid)
    cv2.circle(image, (u, v), 3, colour, -1, cv2.LINE_AA)
    angle = np.deg2rad(detection.angle_deg)
    tip = (round(u + 12 * np.cos(angle)), round(v - 12 * np.sin(angle)))  # ccw on screen
    cv2.line(image, (u, v), tip, colour, 1, cv2.LINE_AA)
    _text(image, f"{detection.colour} {detection.angle_deg:.0f}", (u + 6, v - 6), colour)


def _draw_placement(
    image: np.ndarray,
    placement: Placement,
    surfaces: Sequence[Surface],
    field: int,
    shift: int,
) -> None:
    u, v = placement.point
    r0, r1, c0, c1 = field_window(u, v, field, image.shape)
    cv2.rectangle(image, (c0, r0), (c1 - 1, r1 - 1), _FIELD_COLOUR, 1)
    supports = [s.support for s in surfaces if s.height == placement.state]
    hull = field_hull(np.logical_or.reduce(supports), (u, v), field) if supports else None
    if hull is not None:  # doubled coordinates, drawn as fixed point with one fractional bit
        cv2.polylines(image, [hull], True, _HULL_COLOUR, 1, cv2.LINE_AA, 1)
    for (du, dv), bit in zip(BIT_OFFSETS, placement.bits, strict=True):
        cv2.circle(image, (u + du * shift, v + dv * shift), 1, _ON if bit else _OFF, -1)
    bits = "".join(str(int(b)) for b in placement.bits)
    _text(image, f"s={placement.state} a={placement.action} bits={bits}", (c0, max(r0 - 6, 12)))


def draw_overlay(
    image: np.ndarray,
    detections: Sequence[Detection] = (),
    placement: Placement | None = None,
    surfaces: Sequence[Surface] = (),
    field: int = FIELD,
    shift: int = SHIFT,
    label: str = "",
    area: np.ndarray | None = None,
) -> np.ndarray:
    """A copy of the RGB uint8 `image` with detections, a placement and a label drawn on it.

    Args:
        image: [H, W, 3] uint8 RGB frame; left unchanged.
        detections: perceived blocks: their rectangle, centroid, heading and colour name.
        placement: if given, its receptive field, the hull of the support pixels of its state's
            surfaces inside the field (Fig. 3), the five feature points (green on, red off) in
            `attention.BIT_NAMES` order, and "s=.. a=.. bits=.....".
        surfaces: the surfaces the placement was searched on, for its hull.
        field, shift: the receptive field's side and shift, as in `attention`.
        label: optional text for the top-left corner.
        area: if given, the play area's corners in pixels [k, 2], outlined (thin, white).

    Returns:
        [H, W, 3] uint8, the annotated copy.
    """
    out = np.array(image, dtype=np.uint8, copy=True)
    if area is not None:
        corners = np.rint(np.asarray(area, dtype=float)).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(out, [corners], True, _AREA_COLOUR, 1, cv2.LINE_AA)
    for detection in detections:
        _draw_detection(out, detection)
    if placement is not None:
        _draw_placement(out, placement, surfaces, field, shift)
    if label:
        _text(out, label, (6, 18))
    return out
