"""Overhead-camera calibration: pixel <-> table coordinates (paper §III-A "Motor": "the
overhead camera has been calibrated", so that pixel coordinates convert to the arm's frame).

Method: two (or more) planes. A printed checkerboard is laid flat on the table, and then on
a riser of known height (e.g. 75 mm, the top of a three-block stack); in each view its inner
corners are found (`cv2.findChessboardCornersSB`) and a homography pixel -> table xy is
fitted per plane height (`cv2.findHomography`, least squares over every view at that
height). For a pinhole camera a pixel's viewing ray is a straight line, so its table xy is an
affine function of the height z: the points it hits on the fitted planes fix that line, and
`pixel_to_table(uv, z)` reads it at any z (two planes: linear interpolation; more: a least
squares line). The inverse, `table_to_pixel`, goes through the camera centre, recovered as
the point nearest to all viewing rays: the ray from the centre through (x, y, z) meets a
fitted plane at a point that its homography maps back to a pixel.

Why this and not `cv2.calibrateCamera` + `solvePnP`: the two-plane model is exact for a
pinhole camera, needs no intrinsic model, no initial guess and only flat views at two
heights, which is what a user can set up on the real table with a printed board; it is
what the robot needs (pixels at a known height <-> table points). It does not model lens
distortion: on a camera with visible distortion, undistort the frames first (calibrating the
intrinsics with `cv2.calibrateCamera`) and calibrate the undistorted frames the same way.
Nothing here reads the simulator's camera parameters: only images and the board's corners
(`geometry.board_corners`); the stand-in is calibrated so by `backends.sim.calibrate_sim`.

Conventions: pixels are (u, v) = (column, row), pixel centres at integers; table metres
x, y on the table, z up from its surface (`jaxcur.robot.seams`).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from jaxcur.robot.geometry import BOARD_PATTERN, IMAGE_SHAPE
from jaxcur.robot.pipeline.perception import check_image

PATTERN = BOARD_PATTERN  # inner corners of the 8x6-square board: 7 along x, 5 along y
FORMAT = "jaxcur.calibration/1"


class CalibrationError(ValueError):
    """The calibration views are unusable (board not found, inconsistent corners...)."""


def _homogeneous_apply(h: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Applies 3x3 homographies `h` (..., 3, 3) to points (..., 2)."""
    ones = np.ones((*points.shape[:-1], 1))
    p = np.concatenate([points, ones], axis=-1)
    q = np.einsum("...ij,...j->...i", h, p)
    return q[..., :2] / q[..., 2:3]


@dataclasses.dataclass(frozen=True, eq=False)
class Calibration:
    """Pixel <-> table mapping of the overhead camera, from homographies at known heights.

    heights: the planes' z (metres), at least two distinct ones. homographies: (P, 3, 3),
    pixel (u, v, 1) -> table (x, y, 1) on the plane at heights[i]. rms_mm: the fit's residual
    at the board corners (root mean square, millimetres). The camera centre (`centre`, table
    metres) is derived from them.
    """

    heights: tuple[float, ...]
    homographies: np.ndarray
    rms_mm: float = 0.0
    centre: np.ndarray = dataclasses.field(init=False, repr=False)

    def __post_init__(self) -> None:
        h = np.asarray(self.homographies, dtype=float)
        if h.ndim != 3 or h.shape[1:] != (3, 3) or h.shape[0] != len(self.heights):
            raise CalibrationError(
                f"homographies: expected shape ({len(self.heights)}, 3, 3), got {h.shape}"
            )
        if len(set(self.heights)) < 2 or np.ptp(self.heights) < 1e-3:
            raise CalibrationError(
                f"heights={list(self.heights)}: expected planes at two or more heights "
                "at least 1 mm apart"
            )
        object.__setattr__(self, "heights", tuple(float(z) for z in self.heights))
        object.__setattr__(self, "homographies", h)
        object.__setattr__(self, "centre", self._camera_centre())

    # ----- the viewing rays ----------------------------------------------------------------
    def _ray(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per pixel (..., 2): the ray's xy at the mean height and its slope d(xy)/dz."""
        z = np.asarray(self.heights)
        points = _homogeneous_apply(self.homographies, uv[..., None, :])  # (..., P, 2)
        mean_xy = points.mean(axis=-2)
        dz = z - z.mean()
        slope = np.einsum("p,...pk->...k", dz, points - mean_xy[..., None, :]) / (dz @ dz)
        return mean_xy, slope

    def _camera_centre(self) -> np.ndarray:
        """The point nearest (least squares) to the viewing rays of a grid of pixels."""
        rows, cols = IMAGE_SHAPE[:2]
        u, v = np.meshgrid(np.linspace(0, cols - 1, 9), np.linspace(0, rows - 1, 7))
        xy, slope = self._ray(np.stack([u.ravel(), v.ravel()], axis=1))
        z0 = float(np.mean(self.heights))
        anchors = np.column_stack([xy, np.full(len(xy), z0)])
        dirs = np.column_stack([slope, np.ones(len(xy))])
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        projectors = np.eye(3) - dirs[:, :, None] * dirs[:, None, :]
        a = projectors.sum(axis=0)
        b = np.einsum("nij,nj->i", projectors, anchors)
        return np.linalg.solve(a, b)

    # ----- the public mapping --------------------------------------------------------------
    def pixel_to_table(self, uv: Any, z: Any) -> np.ndarray:
        """Table xy (..., 2) of pixels `uv` (..., 2) seen on a surface at height `z` (metres,
        a float or an array broadcasting against uv[..., 0])."""
        uv = np.asarray(uv, dtype=float)
        if uv.shape[-1:] != (2,):
            raise ValueError(f"uv: expected shape (..., 2), got {uv.shape}")
        xy, slope = self._ray(uv)
        dz = np.asarray(z, dtype=float) - float(np.mean(self.heights))
        return xy + slope * dz[..., None]

    def table_to_pixel(self, xyz: Any, iterations: int = 3) -> np.ndarray:
        """Pixels (..., 2) where table points `xyz` (..., 3) (metres) are seen: the exact
        inverse of `pixel_to_table` at each point's height (to ~1e-6 px)."""
        xyz = np.asarray(xyz, dtype=float)
        if xyz.shape[-1:] != (3,):
            raise ValueError(f"xyz: expected shape (..., 3), got {xyz.shape}")
        # First guess: the ray from the camera centre through the point meets the lowest
        # plane at a point that its homography maps back to a pixel.
        c, z0 = self.centre, self.heights[0]
        t = (z0 - c[2]) / (xyz[..., 2:3] - c[2])
        uv = _homogeneous_apply(
            np.linalg.inv(self.homographies[0]), c[:2] + t * (xyz[..., :2] - c[:2])
        )
        # Then Newton steps on pixel_to_table(uv, z) = xy (its Jacobian by differences).
        z, target, step = xyz[..., 2], xyz[..., :2], 0.5
        du_step, dv_step = np.array([step, 0.0]), np.array([0.0, step])
        for _ in range(iterations):
            here = self.pixel_to_table(uv, z)
            du = (self.pixel_to_table(uv + du_step, z) - here) / step
            dv = (self.pixel_to_table(uv + dv_step, z) - here) / step
            jac = np.stack([du, dv], axis=-1)  # (..., 2 xy, 2 uv)
            uv = uv + np.linalg.solve(jac, (target - here)[..., None])[..., 0]
        return uv

    def image_angle_to_yaw(self, uv: Any, angle_deg: float, z: float) -> float:
        """A detection's on-screen edge angle (degrees, counter-clockwise from +u, see
        `jaxcur.robot.pipeline.perception`) at pixel `uv` on a surface at height `z`, as a table yaw
        (radians, counter-clockwise from +x seen from above) modulo pi/2, in [0, pi/2)."""
        p0 = np.asarray(uv, dtype=float)
        a = math.radians(angle_deg)
        p1 = p0 + 10.0 * np.array([math.cos(a), -math.sin(a)])
        (x0, y0), (x1, y1) = self.pixel_to_table(np.stack([p0, p1]), z)
        return math.atan2(y1 - y0, x1 - x0) % (math.pi / 2)

    def yaw_to_image_angle(self, xyz: Any, yaw: float) -> float:
        """The inverse of `image_angle_to_yaw`: the on-screen angle in [0, 90) degrees of an
        edge at table yaw `yaw` (radians) through the point `xyz`."""
        p = np.asarray(xyz, dtype=float)
        q = p + 0.01 * np.array([math.cos(yaw), math.sin(yaw), 0.0])
        (u0, v0), (u1, v1) = self.table_to_pixel(np.stack([p, q]))
        return math.degrees(math.atan2(-(v1 - v0), u1 - u0)) % 90.0

    # ----- files (JSON; never pickle) ------------------------------------------------------
    def to_json(self, path: str | Path | None = None) -> str:
        """The calibration as JSON text; also written to `path` if given."""
        text = json.dumps(
            {
                "format": FORMAT,
                "heights": list(self.heights),
                "homographies": self.homographies.tolist(),
                "rms_mm": self.rms_mm,
            },
            indent=2,
        )
        if path is not None:
            Path(path).write_text(text + "\n")
        return text

    @classmethod
    def from_json(cls, source: str | Path) -> Calibration:
        """Loads a calibration from JSON text or from a path to a JSON file."""
        text = str(source)
        if not text.lstrip().startswith("{"):
            text = Path(source).read_text()
        try:
            raw = json.loads(text)
        except json.JSONDecodeError as error:
            raise CalibrationError(f"calibration JSON: {error}") from error
        if not isinstance(raw, dict) or raw.get("format") != FORMAT:
            raise CalibrationError(f"calibration JSON: expected format {FORMAT!r}")
        return cls(
            heights=tuple(raw["heights"]),
            homographies=np.asarray(raw["homographies"], dtype=float),
            rms_mm=float(raw.get("rms_mm", 0.0)),
        )


def find_board(image: np.ndarray, pattern: tuple[int, int] = PATTERN) -> np.ndarray | None:
    """The checkerboard's inner corners (N, 2) in (u, v), in OpenCV's order, or None.

    `cv2.findChessboardCorners` refined by `cv2.cornerSubPix` (within ~0.2 px of the true
    corners on the stand-in's renders, better there than `findChessboardCornersSB`, which is
    the fallback when the classic detector fails)."""
    gray = cv2.cvtColor(check_image(image), cv2.COLOR_RGB2GRAY)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, pattern, flags=flags)
    if found:
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
        corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), criteria)
    else:
        flags = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
        found, corners = cv2.findChessboardCornersSB(gray, pattern, flags=flags)
    if not found:
        return None
    return corners.reshape(-1, 2).astype(float)


def _order_corners(
    corners: np.ndarray, pattern: tuple[int, int], x_direction: np.ndarray
) -> np.ndarray:
    """Reorders detected corners to the table order: rows along +x, from -x,-y, +y next.

    The board is symmetric under a half turn, so which end is -x is taken from
    `x_direction` (the rough on-screen direction of table +x); the handedness is fixed by
    the camera looking down at the table: on screen, +y is +x turned counter-clockwise.
    """
    nx, ny = pattern
    grid = corners.reshape(ny, nx, 2)
    along = (grid[:, 1:] - grid[:, :-1]).mean(axis=(0, 1))
    if along @ x_direction < 0:
        grid = grid[:, ::-1]
        along = -along
    across = (grid[1:] - grid[:-1]).mean(axis=(0, 1))
    ccw = np.array([along[1], -along[0]])  # `along` turned counter-clockwise on screen
    if across @ ccw < 0:
        grid = grid[::-1]
    return grid.reshape(-1, 2)


def calibrate(
    views: Sequence[tuple[np.ndarray, np.ndarray]],
    pattern: tuple[int, int] = PATTERN,
    x_direction: tuple[float, float] = (1.0, 0.0),
) -> Calibration:
    """Calibrates from views of a flat checkerboard: (RGB image, its inner corners in table
    metres (K, 3), row-major along +x from the -x,-y corner, all at one height).

    Needs views at two or more heights (e.g. on the table and on a riser). `x_direction` is
    the rough on-screen direction of table +x (within 90°; default: image right), which
    settles the board's half-turn symmetry. Raises `CalibrationError` naming the view whose
    board is not found or whose corners are inconsistent.
    """
    nx, ny = pattern
    direction = np.asarray(x_direction, dtype=float)
    by_height: dict[float, tuple[list[np.ndarray], list[np.ndarray]]] = {}
    for i, view in enumerate(views):
        if not isinstance(view, (tuple, list)) or len(view) != 2:
            raise CalibrationError(f"view {i}: expected a pair (image, corners_table)")
        image, table = view
        try:
            check_image(image)
        except ValueError as error:
            raise CalibrationError(f"view {i}: {error}") from None
        table = np.asarray(table, dtype=float)
        if table.shape != (nx * ny, 3):
            raise CalibrationError(
                f"view {i}: corners_table has shape {table.shape}, expected ({nx * ny}, 3)"
            )
        if np.ptp(table[:, 2]) > 1e-6:
            raise CalibrationError(f"view {i}: the board's corners are not at one height")
        corners = find_board(image, pattern)
        if corners is None:
            raise CalibrationError(
                f"view {i}: checkerboard with {nx}x{ny} inner corners not found in the image"
            )
        key = round(float(table[0, 2]), 4)
        pixels, points = by_height.setdefault(key, ([], []))
        pixels.append(_order_corners(corners, pattern, direction))
        points.append(table[:, :2])
    if len(by_height) < 2:
        raise CalibrationError(
            f"views at heights {sorted(by_height)} m: expected the board at two or more "
            "heights (e.g. on the table and on a riser)"
        )
    heights, homographies, residuals = [], [], []
    for z, (pixels, points) in sorted(by_height.items()):
        src, dst = np.concatenate(pixels), np.concatenate(points)
        h, _ = cv2.findHomography(src, dst, 0)
        if h is None:
            raise CalibrationError(f"plane z={z}: homography fit failed")
        heights.append(z)
        homographies.append(h)
        residuals.append(_homogeneous_apply(h, src) - dst)
    rms = float(np.sqrt(np.mean(np.concatenate(residuals) ** 2)) * 1000.0)
    return Calibration(heights=tuple(heights), homographies=np.stack(homographies), rms_mm=rms)
