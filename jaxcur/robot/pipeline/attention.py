"""Attention (paper §III-A, Figs. 3-4): receptive fields to (state, action), and the biased search.

A receptive field is the `FIELD` x `FIELD` window centred at a candidate placement point
(u, v) = (column, row): rows `v - FIELD // 2 ... v - FIELD // 2 + FIELD - 1`, and the same for
columns, clipped at the image border. Its *state* is the highest stack whose top shows in the
window; its *action* is the number of on-bits among five convex-hull features of the pixels
"of all blocks beneath" (a stack's `Surface.support`), taken with the field centred at the
point and at the point shifted `SHIFT` px Up, Down, Left and Right (Fig. 3).

Pixel convention of the hull: every on-pixel is its unit square, so the hull is that of the
squares' corners (pixel (x, y) covers [x - 1/2, x + 1/2] x [y - 1/2, y + 1/2]) and the field
centre is the centre of pixel (u, v). A lone pixel has area, an on-pixel at the centre always
gives 1, and a centre on the hull's boundary counts as inside. All hull arithmetic is done in
doubled coordinates, where corners and centres are integers, so it is exact.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence

import cv2
import numpy as np

from jaxcur.robot.geometry import IMAGE_HW, MAX_HEIGHT

FIELD = 40  # receptive-field side in pixels (§III-A)
SHIFT = 3  # pixels the field moves Up, Down, Left and Right (§III-A)
BIT_NAMES = ("centre", "up", "down", "left", "right")  # order of `feature_bits`

BIT_OFFSETS = ((0, 0), (0, -1), (0, 1), (-1, 0), (1, 0))  # (du, dv) per bit, in shifts
# Hull tests compare sums of two ratios p/q of integers with |q| <= FIELD + 1 against 0; a
# non-zero one is at least 1 / (FIELD + 1)^2 away, so this tolerance only absorbs rounding.
_EPS = 1e-9
_CHUNK = 4096  # points per vectorised hull batch, to bound memory
_TILE = 16  # side of the tiles whose fields share one hull pre-test


@dataclasses.dataclass(frozen=True, eq=False)
class Surface:
    """One stack as seen from above, built by the memory module from the world model.

    Attributes:
        height: number of blocks in the stack, >= 1.
        top: [H, W] bool, the pixels the stack covers seen from above (its top block).
        support: [H, W] bool, the pixels of *all* blocks of the stack (the intersection of
            their footprints at the stack's top surface), the binary image of §III-A.
    """

    height: int
    top: np.ndarray
    support: np.ndarray

    def __post_init__(self) -> None:
        if self.height < 1:
            raise ValueError(f"Surface.height={self.height}: expected >= 1")
        top, support = np.asarray(self.top, dtype=bool), np.asarray(self.support, dtype=bool)
        if top.ndim != 2 or top.shape != support.shape:
            raise ValueError(
                f"Surface masks: expected two 2-D masks of one shape, got top {top.shape} "
                f"and support {support.shape}"
            )
        object.__setattr__(self, "top", top)
        object.__setattr__(self, "support", support)


@dataclasses.dataclass(frozen=True, eq=False)
class Placement:
    """A placement location found by `search`.

    Attributes:
        point: (u, v) pixel of the field centre.
        state: stack height under the field (0 = table).
        action: number of on-bits in `bits`.
        bits: [5] bool features in `BIT_NAMES` order.
        rank: index of the (state, action) pair in the ranked list given to `search`.
    """

    point: tuple[int, int]
    state: int
    action: int
    bits: np.ndarray
    rank: int


def _pixel(point: Sequence[float]) -> tuple[int, int]:
    return round(float(point[0])), round(float(point[1]))


def field_window(u: int, v: int, field: int, shape: tuple[int, ...]) -> tuple[int, int, int, int]:
    """Row and column bounds [r0, r1) x [c0, c1) of the field centred at pixel (u, v), clipped."""
    half = field // 2
    r0, c0 = max(v - half, 0), max(u - half, 0)
    r1, c1 = min(v - half + field, shape[0]), min(u - half + field, shape[1])
    return r0, r1, c0, c1


def field_hull(mask: np.ndarray, point: Sequence[float], field: int = FIELD) -> np.ndarray | None:
    """The convex hull of the on-pixels in the field at `point`, as unit squares (Fig. 3).

    Returns:
        [K, 1, 2] int32 hull vertices (x, y) in doubled pixel coordinates (pixel (c, r) has
        corners (2c -/+ 1, 2r -/+ 1)), as cv2.convexHull gives them; None if no on-pixel.
    """
    mask = np.asarray(mask, dtype=bool)
    u, v = _pixel(point)
    r0, r1, c0, c1 = field_window(u, v, field, mask.shape)
    if r0 >= r1 or c0 >= c1:
        return None
    ys, xs = np.nonzero(mask[r0:r1, c0:c1])
    if ys.size == 0:
        return None
    x, y = 2 * (xs + c0), 2 * (ys + r0)
    corners = np.stack(
        [
            np.concatenate([x - 1, x + 1, x - 1, x + 1]),
            np.concatenate([y - 1, y - 1, y + 1, y + 1]),
        ],
        axis=1,
    ).astype(np.int32)
    return cv2.convexHull(corners)


def hull_feature(mask: np.ndarray, point: Sequence[float], field: int = FIELD) -> bool:
    """The convex-hull feature of §III-A and Fig. 3(a)-(c).

    Args:
        mask: [H, W] bool, pixels of all blocks beneath (e.g. a union of `Surface.support`).
        point: (u, v) field centre; rounded to the nearest pixel.
        field: side of the square receptive field in pixels.

    Returns:
        Whether the centre of pixel (u, v) lies inside or on the convex hull of the on-pixels
        (as unit squares) in the field window; False when the window holds no on-pixel.
    """
    hull = field_hull(mask, point, field)
    if hull is None:
        return False
    u, v = _pixel(point)
    return cv2.pointPolygonTest(hull, (2.0 * u, 2.0 * v), False) >= 0


def feature_bits(
    mask: np.ndarray, point: Sequence[float], field: int = FIELD, shift: int = SHIFT
) -> np.ndarray:
    """The five features of §III-A / Fig. 3(e)-(f): `hull_feature` at the point and shifted.

    Each shifted field is its own window, centred at the shifted point, and tests that centre.

    Returns:
        [5] bool in `BIT_NAMES` order: centre, up (v - shift), down (v + shift),
        left (u - shift), right (u + shift).
    """
    u, v = _pixel(point)
    return np.array(
        [hull_feature(mask, (u + du * shift, v + dv * shift), field) for du, dv in BIT_OFFSETS]
    )


def state_action(
    surfaces: Sequence[Surface], point: Sequence[float], field: int = FIELD, shift: int = SHIFT
) -> tuple[int, int, np.ndarray]:
    """The (state, action) of the receptive field at `point` (§III-A, Fig. 4).

    The state is the maximum height among surfaces whose `top` shows in the field (0 if none);
    the binary image is the union of `support` over the surfaces of that height, so two
    separate blocks of one height both count (Fig. 3(c)); the action counts the on-bits.

    Returns:
        (state, action, bits) with bits as in `feature_bits`; state 0 has action 0.
    """
    u, v = _pixel(point)
    state = 0
    for surface in surfaces:
        r0, r1, c0, c1 = field_window(u, v, field, surface.top.shape)
        if surface.height > state and surface.top[r0:r1, c0:c1].any():
            state = surface.height
    if state == 0:
        return 0, 0, np.zeros(len(BIT_OFFSETS), dtype=bool)
    mask = np.logical_or.reduce([s.support for s in surfaces if s.height == state])
    bits = feature_bits(mask, (u, v), field, shift)
    return state, int(bits.sum()), bits


class _RowExtents:
    """Per row of a mask, the nearest on-pixel at or right / left of any column.

    Within a window's columns [c0, c1] a row's leftmost on-pixel is `left(r, c0)` (if it is
    <= c1) and its rightmost is `right(r, c1)`; a window's hull is the hull of the outer corners
    of those two pixels on every row. Only the rows with on-pixels and the columns of the
    mask's bounding box are stored; a last row and column hold the "none" sentinels.
    """

    def __init__(self, mask: np.ndarray) -> None:
        self.shape = mask.shape
        height, width = mask.shape
        active = np.flatnonzero(mask.any(axis=1))
        cols = np.flatnonzero(mask.any(axis=0))
        self.c0, self.w = (int(cols[0]), int(cols[-1] - cols[0] + 1)) if cols.size else (0, 0)
        self.row_index = np.full(height, len(active))
        self.row_index[active] = np.arange(len(active))
        sub = mask[active, self.c0 : self.c0 + self.w]
        cols = np.arange(self.c0, self.c0 + self.w, dtype=np.int32)
        nearest_right = np.minimum.accumulate(np.where(sub, cols, width)[:, ::-1], axis=1)[:, ::-1]
        nearest_left = np.maximum.accumulate(np.where(sub, cols, -1), axis=1)
        self.next_right = np.full((len(active) + 1, self.w + 1), width, dtype=np.int32)
        self.next_right[:-1, :-1] = nearest_right
        self.prev_left = np.full((len(active) + 1, self.w + 1), -1, dtype=np.int32)
        self.prev_left[:-1, 1:] = nearest_left

    def left(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Column of the first on-pixel at or right of `cols` in `rows` (width if none)."""
        return self.next_right[self.row_index[rows], np.clip(cols - self.c0, 0, self.w)]

    def right(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Column of the last on-pixel at or left of `cols` in `rows` (-1 if none)."""
        return self.prev_left[self.row_index[rows], np.clip(cols - self.c0 + 1, 0, self.w)]


def _hull_centres(ext: _RowExtents, us: np.ndarray, vs: np.ndarray, field: int) -> np.ndarray:
    """`hull_feature` at many points at once, without cv2.

    P lies in the hull iff the hull meets the line y = P.y in a segment containing P.x. No
    corner lies on that line (corners sit at half-integer rows), so the segment's left end is
    the min over corners a above and b below of where segment ab crosses it, and
    cross(a, b) <= P.x  <=>  (a.x - P.x) / |a.y - P.y| + (b.x - P.x) / |b.y - P.y| <= 0,
    which separates into a min over a plus a min over b (the right end: max, >= 0). Only the
    outer corners of each row's leftmost and rightmost on-pixel can attain these extremes.
    """
    height, width = ext.shape
    half = field // 2
    k = np.arange(-half, field - half)  # row offsets; row k's corners are 2|k| -/+ 1 from P
    near = 1.0 / np.maximum(2 * np.abs(k) - 1, 1)  # at k = 0 each side has one corner, 1 away
    far = np.where(k == 0, 1.0, 1.0 / (2 * np.abs(k) + 1))
    c0, c1 = np.maximum(us - half, 0), np.minimum(us - half + field - 1, width - 1)
    cols_ok = (c0 <= c1)[:, None]
    c0, c1 = c0[:, None], c1[:, None]
    rows = vs[:, None] + k[None, :]
    rows_ok = (rows >= 0) & (rows < height)
    rows = np.clip(rows, 0, height - 1)
    xl, xr = ext.left(rows, c0), ext.right(rows, c1)
    ok = rows_ok & cols_ok & (xl <= c1)
    left, right = 2 * (xl - us[:, None]) - 1, 2 * (xr - us[:, None]) + 1
    # The smaller ratio of a row's two corners comes from the nearer one when dx < 0.
    left = np.where(ok, left * np.where(left < 0, near, far), np.inf)
    right = np.where(ok, right * np.where(right > 0, near, far), -np.inf)
    above, below = slice(None, half + 1), slice(half, None)  # row k = 0 belongs to both
    # An empty side leaves an infinite extreme, so the sums below fail as they should.
    return (left[:, above].min(axis=1) + left[:, below].min(axis=1) <= _EPS) & (
        right[:, above].max(axis=1) + right[:, below].max(axis=1) >= -_EPS
    )


def hull_features(mask: np.ndarray, points: np.ndarray, field: int = FIELD) -> np.ndarray:
    """`hull_feature` at every row of `points` ([N, 2] integer (u, v)), vectorised; [N] bool."""
    mask = np.asarray(mask, dtype=bool)
    points = np.asarray(points, dtype=np.int64).reshape(-1, 2)
    return _hull_centres_chunked(_RowExtents(mask), points[:, 0], points[:, 1], field)


def _hull_centres_chunked(
    ext: _RowExtents, us: np.ndarray, vs: np.ndarray, field: int
) -> np.ndarray:
    """`_hull_centres` over [N] points in chunks of `_CHUNK`, bounding its [N, field] work."""
    out = np.zeros(len(us), dtype=bool)
    for start in range(0, len(us), _CHUNK):
        sl = slice(start, start + _CHUNK)
        out[sl] = _hull_centres(ext, us[sl], vs[sl], field)
    return out


def _window_any(mask: np.ndarray, field: int) -> np.ndarray:
    """[H, W] bool: whether the field centred at each pixel holds an on-pixel of `mask`."""
    kernel = np.ones((field, field), dtype=np.uint8)
    anchor = (field // 2, field // 2)  # the window [u - field // 2, u - field // 2 + field)
    grown = cv2.dilate(
        mask.view(np.uint8), kernel, anchor=anchor, borderType=cv2.BORDER_CONSTANT, borderValue=0
    )
    return grown > 0


def _near_hulls(ext: _RowExtents, todo: np.ndarray, field: int) -> np.ndarray:
    """[H, W] bool, a superset of the `todo` pixels whose field's hull holds their centre.

    Every field centred in a `_TILE`-pixel tile lies in the tile's grown window, so its hull
    lies in that window's hull; points outside need no exact test. Each window's hull is filled
    from its exact doubled-coordinate corners (`shift=1`), and the result grown by a pixel to
    absorb the rasteriser's rounding.
    """
    height, width = ext.shape
    half, span = field // 2, _TILE + field - 1
    rows_t, cols_t = -(-height // _TILE), -(-width // _TILE)
    padded = np.zeros((rows_t * _TILE, cols_t * _TILE), dtype=bool)
    padded[:height, :width] = todo
    tiles = np.argwhere(padded.reshape(rows_t, _TILE, cols_t, _TILE).any(axis=(1, 3)))
    r0, c0 = tiles[:, :1] * _TILE, tiles[:, 1:] * _TILE  # [T, 1] tile origins
    rows = r0 - half + np.arange(span)  # [T, span] rows of the grown windows
    w0, w1 = np.maximum(c0 - half, 0), np.minimum(c0 - half + span, width) - 1
    safe = np.clip(rows, 0, height - 1)
    xl, xr = ext.left(safe, w0), ext.right(safe, w1)
    ok = (rows >= 0) & (rows < height) & (xl <= w1)
    # Corners relative to a canvas one pixel larger than the tile on every side.
    y, xl, xr = 2 * (rows - r0 + 1), 2 * (xl - c0 + 1), 2 * (xr - c0 + 1)
    corners = np.stack(
        [
            np.concatenate([xl - 1, xl - 1, xr + 1, xr + 1], axis=1),
            np.concatenate([y - 1, y + 1, y - 1, y + 1], axis=1),
        ],
        axis=-1,
    ).astype(np.int32)
    ok = np.tile(ok, 4)
    out = np.zeros((rows_t * _TILE + 2, cols_t * _TILE + 2), dtype=np.uint8)
    canvas = np.zeros((_TILE + 2, _TILE + 2), dtype=np.uint8)
    for t in np.flatnonzero(ok.any(axis=1)):
        canvas[:] = 0
        cv2.fillConvexPoly(canvas, cv2.convexHull(corners[t][ok[t]]), 1, cv2.LINE_8, 1)
        i, j = tiles[t] * _TILE
        out[i : i + _TILE + 2, j : j + _TILE + 2] |= canvas
    grown = cv2.dilate(out, np.ones((3, 3), np.uint8))
    return grown[1 : height + 1, 1 : width + 1] > 0


class Scene:
    """The attention maps of one scene, computed once and shared by every wanted pair.

    Built from the stacks (`surfaces`, from the memory module), an optional [H, W] bool
    `floor_mask` of allowed centre points for state 0, and the grid spacing `step` (px) of
    candidate points; `search` and `admitted_pairs` answer from it, so a caller that asks
    both of one scene (the play loop) computes the maps once.

    Candidates lie on the grid `us` x `vs`. Everything about stacks is computed in a region of
    interest (ROI): the bounding box of all stack pixels grown by a field and a shift, outside
    which every grid point sees the bare table (state 0). `state` holds the states of the grid
    points in the ROI, the block `vs[rows]` x `us[cols]` of the grid.
    """

    def __init__(
        self, surfaces: Sequence[Surface], floor_mask: np.ndarray | None = None, step: int = 1
    ) -> None:
        if step < 1:
            raise ValueError(f"step={step}: expected >= 1")
        if surfaces:
            shape = surfaces[0].top.shape
        else:
            shape = np.shape(floor_mask) if floor_mask is not None else IMAGE_HW
        half, lo = FIELD // 2, FIELD // 2 + SHIFT
        self.us = np.arange(lo, shape[1] - FIELD + half - SHIFT + 1, step)
        self.vs = np.arange(lo, shape[0] - FIELD + half - SHIFT + 1, step)
        self.allowed = None
        if floor_mask is not None:
            self.allowed = np.asarray(floor_mask, dtype=bool)[np.ix_(self.vs, self.us)]
        self.origin = (0, 0)
        self.rows, self.cols = slice(0, 0), slice(0, 0)
        self.state = np.zeros((0, 0), dtype=np.int64)
        self.support: dict[int, np.ndarray] = {}
        self._actions: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        boxes = [cv2.boundingRect(m.view(np.uint8)) for s in surfaces for m in (s.top, s.support)]
        boxes = [(x, y, x + w, y + h) for x, y, w, h in boxes if w > 0]
        if not boxes:
            return
        margin = FIELD + SHIFT
        c0, r0 = (max(min(b[i] for b in boxes) - margin, 0) for i in (0, 1))
        c1 = min(max(b[2] for b in boxes) + margin, shape[1])
        r1 = min(max(b[3] for b in boxes) + margin, shape[0])
        self.origin = (c0, r0)
        tops: dict[int, np.ndarray] = {}
        for surface in surfaces:
            h = surface.height
            top, support = surface.top[r0:r1, c0:c1], surface.support[r0:r1, c0:c1]
            tops[h] = tops[h] | top if h in tops else top
            self.support[h] = self.support[h] | support if h in self.support else support
        state = np.zeros((r1 - r0, c1 - c0), dtype=np.int8)
        for h in sorted(tops):  # ascending, so the highest stack showing in a field wins
            state[_window_any(tops[h], FIELD)] = h
        self.rows = slice(*np.searchsorted(self.vs, (r0, r1)))
        self.cols = slice(*np.searchsorted(self.us, (c0, c1)))
        self.state = state[np.ix_(self.vs[self.rows] - r0, self.us[self.cols] - c0)]

    def actions(self, h: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(points [N, 2] (u, v), bits [N, 5], actions [N]) of the grid points of state h > 0.

        The centre bit is computed once per pixel the five fields need; on-pixels are inside
        for free, and pixels outside the hull of their tile's window cannot be inside it.
        """
        if h not in self._actions:
            mask = self.support[h]
            iv, iu = np.nonzero(self.state == h)
            u, v = self.us[self.cols][iu], self.vs[self.rows][iv]
            width = mask.shape[1]
            flat = (v - self.origin[1]) * width + (u - self.origin[0])
            taps = flat[:, None] + np.array(
                [dv * SHIFT * width + du * SHIFT for du, dv in BIT_OFFSETS]
            )
            need: np.ndarray = np.zeros(mask.size, dtype=bool)
            need[taps] = True
            need = need.reshape(mask.shape)
            centre = mask & need
            todo = need & ~mask
            if mask.any():
                ext = _RowExtents(mask)
                vs, us = np.nonzero(todo & _near_hulls(ext, todo, FIELD))
                centre[vs, us] = _hull_centres_chunked(ext, us, vs, FIELD)
            bits = centre.ravel()[taps]
            self._actions[h] = (np.stack([u, v], axis=1), bits, bits.sum(axis=1))
        return self._actions[h]

    def signed_distance(self, h: int, points: np.ndarray) -> np.ndarray:
        """Approximate distance of pixel centres to the height-h support edge; > 0 inside.

        Computed around the points only: a field's worth of margin holds their nearest edge.
        """
        lu, lv = points[:, 0] - self.origin[0], points[:, 1] - self.origin[1]
        r0, c0 = max(lv.min() - FIELD, 0), max(lu.min() - FIELD, 0)
        mask = self.support[h][r0 : lv.max() + FIELD + 1, c0 : lu.max() + FIELD + 1]
        mask = mask.astype(np.uint8)
        inside = cv2.distanceTransform(mask, cv2.DIST_L2, cv2.DIST_MASK_5)
        outside = cv2.distanceTransform(1 - mask, cv2.DIST_L2, cv2.DIST_MASK_5)
        lv, lu = lv - r0, lu - c0
        return np.where(mask[lv, lu] > 0, inside[lv, lu] - 0.5, 0.5 - outside[lv, lu])

    def _floor_distance(self) -> np.ndarray | None:
        """Squared pixel distance of each grid point from the centroid of the allowed grid
        points; inf where the point is not free floor. None if nothing is allowed."""
        if self.allowed is None:
            cu, cv_ = self.us.mean(), self.vs.mean()
        elif self.allowed.any():
            count = self.allowed.sum()
            cu = self.allowed.sum(axis=0) @ self.us / count
            cv_ = self.allowed.sum(axis=1) @ self.vs / count
        else:
            return None
        distance = (self.vs[:, None] - cv_) ** 2 + (self.us[None, :] - cu) ** 2
        if self.allowed is not None:
            distance[~self.allowed] = np.inf
        distance[self.rows, self.cols][self.state > 0] = np.inf
        return distance

    def free_point(self) -> tuple[int, int] | None:
        """The free-floor grid point nearest the centroid of the allowed grid points, if any.

        Free: no stack top in the field (state 0), and allowed by the floor mask.
        """
        distance = self._floor_distance()
        if distance is None:
            return None
        best = np.argmin(distance)  # ties: first in raster order
        v, u = np.unravel_index(best, distance.shape)
        if np.isinf(distance[v, u]):
            return None
        return int(self.us[u]), int(self.vs[v])

    def free_points(self, limit: int, spacing: float) -> list[tuple[int, int]]:
        """Up to `limit` free-floor grid points, nearest the centroid first as in
        `free_point` (whose point comes first), each at least `spacing` px from those
        before it."""
        distance = self._floor_distance()
        if distance is None:
            return []
        points: list[tuple[int, int]] = []
        for flat in np.argsort(distance, axis=None, kind="stable"):
            v, u = np.unravel_index(flat, distance.shape)
            if np.isinf(distance[v, u]) or len(points) == limit:
                break
            point = (int(self.us[u]), int(self.vs[v]))
            if all(math.dist(point, q) >= spacing for q in points):
                points.append(point)
        return points

    def admits(self, state: int) -> bool:
        return state == 0 or (state in self.support and state < MAX_HEIGHT)

    def search(self, ranked_pairs: Iterable[tuple[int, int]]) -> Placement | None:
        """The biased search of §III-A: the first wanted (state, action) the scene admits.

        Candidates are the grid points (every `step` px) whose field, shifted fields included,
        lies inside the image. For a state s > 0 they are the points whose field shows a stack of
        height s (and none higher), ordered by how near their signed distance to the height-s
        support edge is to where the wanted action is likely: deepest first for 5 bits, just inside
        for 4 and 3, on the edge for 2, just outside for 1 and further out for 0. For state 0 they
        are the free-floor points (no top in the field, inside `floor_mask` if given) nearest the
        centre of the allowed area first. The state-action of all candidates of one state is
        evaluated at once and cached, and the search halts at the first pair in `ranked_pairs`
        with a matching candidate. States >= `MAX_HEIGHT` are never admitted.

        Args:
            ranked_pairs: (state, action) pairs, most wanted first.

        Returns:
            The placement, or None if the scene admits none of the pairs.
        """
        for rank, (state, action) in enumerate(ranked_pairs):
            if not self.admits(state):
                continue
            if state == 0:
                point = self.free_point() if action == 0 else None
                if point is None:
                    continue
                return Placement(point, 0, 0, np.zeros(len(BIT_OFFSETS), dtype=bool), rank)
            points, bits, actions = self.actions(state)
            hits = np.flatnonzero(actions == action)
            if hits.size == 0:
                continue
            distance = self.signed_distance(state, points[hits])
            target = _action_target(action)
            score = -distance if np.isinf(target) else np.abs(distance - target)
            best = hits[np.lexsort((points[hits, 0], points[hits, 1], score))[0]]
            point = (int(points[best, 0]), int(points[best, 1]))
            return Placement(point, state, int(action), bits[best].copy(), rank)
        return None

    def admitted_pairs(self) -> set[tuple[int, int]]:
        """Every (state, action) at some grid point of the scene, as `search` sees it (Fig. 4).

        States >= `MAX_HEIGHT` are left out, and state 0 counts only at free-floor points
        inside the floor mask.
        """
        pairs = {(0, 0)} if self.free_point() is not None else set()
        for h in self.support:
            if self.admits(h):
                pairs |= {(h, int(a)) for a in np.unique(self.actions(h)[2])}
        return pairs


def _action_target(action: int) -> float:
    """Signed distance to the support edge where `action` bits are most likely (Fig. 3(e)-(f)).

    Deep inside gives all five bits; within `SHIFT` px inside a straight edge, four; near a
    corner, fewer; within `SHIFT` px outside an edge, one; further out, none.
    """
    return {0: -(SHIFT + 1.5), 1: -1.5, 2: -0.5, 3: 1.0, 4: 1.5, 5: np.inf}[action]


def search(
    ranked_pairs: Iterable[tuple[int, int]],
    surfaces: Sequence[Surface],
    floor_mask: np.ndarray | None = None,
    step: int = 1,
) -> Placement | None:
    """The biased search of §III-A on a fresh `Scene` (see `Scene.search`)."""
    return Scene(surfaces, floor_mask, step).search(ranked_pairs)


def admitted_pairs(
    surfaces: Sequence[Surface], floor_mask: np.ndarray | None = None, step: int = 1
) -> set[tuple[int, int]]:
    """Every (state, action) the scene admits, on a fresh `Scene` (see `Scene.admitted_pairs`)."""
    return Scene(surfaces, floor_mask, step).admitted_pairs()
