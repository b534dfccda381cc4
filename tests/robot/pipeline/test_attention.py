"""Attention (paper §III-A, Figs. 3-4): hull features, state-action, and the biased search."""

import itertools

import cv2
import numpy as np
import pytest

from jaxcur.robot.geometry import IMAGE_HW, MAX_HEIGHT
from jaxcur.robot.pipeline import attention
from jaxcur.robot.pipeline.attention import (
    FIELD,
    SHIFT,
    Surface,
    admitted_pairs,
    feature_bits,
    hull_feature,
    hull_features,
    search,
    state_action,
)

H, W = IMAGE_HW


def rect(r0: int, r1: int, c0: int, c1: int) -> np.ndarray:
    """A block footprint covering rows r0..r1 and columns c0..c1, inclusive."""
    mask = np.zeros(IMAGE_HW, dtype=bool)
    mask[r0 : r1 + 1, c0 : c1 + 1] = True
    return mask


def rotated(cu: float, cv: float, side: float, angle: float) -> np.ndarray:
    mask = np.zeros(IMAGE_HW, dtype=np.uint8)
    box = cv2.boxPoints(((cu, cv), (side, side), angle))
    cv2.fillConvexPoly(mask, np.round(box).astype(np.int32), 1)
    return mask.astype(bool)


def stack(*blocks: np.ndarray) -> Surface:
    """A stack of the given footprints, bottom first (as the memory module builds it)."""
    return Surface(len(blocks), blocks[-1], np.logical_and.reduce(blocks))


# ----- the plain reference: monotone-chain hull and point-in-polygon, no cv2 -------------------


def reference_hull_feature(mask: np.ndarray, point: tuple[int, int], field: int = FIELD) -> bool:
    u, v = point
    half = field // 2
    r0, c0 = max(v - half, 0), max(u - half, 0)
    r1, c1 = min(v - half + field, mask.shape[0]), min(u - half + field, mask.shape[1])
    if r0 >= r1 or c0 >= c1:
        return False
    ys, xs = np.nonzero(mask[r0:r1, c0:c1])
    if ys.size == 0:
        return False
    x, y = 2 * (xs + c0), 2 * (ys + r0)  # doubled coordinates: corners at 2c -/+ 1
    corners = {
        (int(a + dx), int(b + dy))
        for a, b in zip(x, y, strict=True)
        for dx in (-1, 1)
        for dy in (-1, 1)
    }
    pts = sorted(corners)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    hull = lower[:-1] + upper[:-1]  # counter-clockwise in (x, y)
    q = (2 * u, 2 * v)
    return all(cross(hull[i], hull[(i + 1) % len(hull)], q) >= 0 for i in range(len(hull)))


def random_mask(rng: np.random.Generator) -> np.ndarray:
    mask = np.zeros(IMAGE_HW, dtype=bool)
    for _ in range(rng.integers(1, 4)):
        r, c = rng.integers(-10, H), rng.integers(-10, W)
        mask[max(r, 0) : r + rng.integers(1, 30), max(c, 0) : c + rng.integers(1, 30)] = True
    if rng.random() < 0.5:
        mask |= rotated(*rng.uniform(0, 640, 2), rng.uniform(5, 30), rng.uniform(0, 90))
    if rng.random() < 0.3:
        mask |= rng.random(IMAGE_HW) < 0.0005  # lone pixels
    return mask


def random_points(rng: np.random.Generator, mask: np.ndarray, n: int) -> np.ndarray:
    """Points anywhere (borders included) and points near the mask's pixels."""
    anywhere = np.stack([rng.integers(-25, W + 25, n), rng.integers(-25, H + 25, n)], axis=1)
    ys, xs = np.nonzero(mask)
    near = np.stack([xs, ys], axis=1)[rng.integers(0, len(xs), n)] + rng.integers(-22, 23, (n, 2))
    return np.concatenate([anywhere, near])


def test_hull_feature_agrees_with_reference_on_random_masks():
    rng = np.random.default_rng(0)
    checked = hits = 0
    for _ in range(40):
        mask = random_mask(rng)
        points = random_points(rng, mask, 8)
        for point in map(tuple, points.tolist()):
            expected = reference_hull_feature(mask, point)
            assert hull_feature(mask, point) == expected, point
            checked, hits = checked + 1, hits + expected
    assert checked == 640 and 0 < hits < checked  # both outcomes were exercised


def test_vectorised_hull_features_agree_with_reference():
    rng = np.random.default_rng(1)
    for _ in range(30):
        mask = random_mask(rng)
        points = random_points(rng, mask, 40)
        expected = [reference_hull_feature(mask, tuple(p)) for p in points.tolist()]
        np.testing.assert_array_equal(hull_features(mask, points), expected)


def test_hull_of_a_gap_and_of_the_boundary():
    mask = rect(100, 120, 100, 110) | rect(100, 120, 118, 128)  # a 7-px gap at columns 111..117
    assert hull_feature(mask, (114, 110)) and not mask[110, 114]
    single = rect(200, 200, 300, 300)  # one pixel: its square holds its centre only
    assert hull_feature(single, (300, 200))
    assert not hull_feature(single, (301, 200)) and not hull_feature(single, (300, 199))
    line = rect(300, 300, 100, 130) | rect(302, 302, 100, 130)  # centre row 301 on the hull edge
    assert hull_feature(line, (115, 301)) and not hull_feature(line, (131, 301))
    assert not hull_feature(np.zeros(IMAGE_HW, dtype=bool), (320, 240))
    assert not hull_feature(single, (-100, -100))


# ----- Fig. 3 --------------------------------------------------------------------------------

BLOCK = rect(200, 225, 300, 325)  # a 26 x 26 px block


def test_fig3a_inside_gives_one():
    assert hull_feature(BLOCK, (312, 212))


def test_fig3b_outside_gives_zero():
    assert BLOCK[200:260, 290:330].any()  # the field at (290, 212) sees the block
    assert not hull_feature(BLOCK, (290, 212))


def test_fig3c_between_two_blocks_gives_one():
    left, right = rect(200, 225, 300, 325), rect(200, 225, 334, 359)  # 8 px apart
    point = (329, 212)
    assert not hull_feature(left, point) and not hull_feature(right, point)
    assert hull_feature(left | right, point)
    surfaces = [stack(left), stack(right)]  # two height-1 stacks: their union counts
    state, _, bits = state_action(surfaces, point)
    assert state == 1 and bits[0]


def test_fig3d_stack_uses_the_intersection_of_all_blocks():
    lower, upper = rect(200, 225, 300, 325), rect(200, 225, 310, 335)  # upper overhangs right
    tower = stack(lower, upper)
    np.testing.assert_array_equal(tower.support, rect(200, 225, 310, 325))
    point = (331, 212)  # on the top block, beyond the block beneath it
    assert upper[212, 331] and not lower[212, 331]
    assert hull_feature(tower.top, point)  # the top block alone would say "supported"
    state, action, bits = state_action([tower], point)
    assert state == 2 and not bits[0] and action == 0
    state, action, bits = state_action([tower], (317, 212))
    assert state == 2 and action == 5


@pytest.mark.parametrize(
    ("block", "point", "bits"),
    [
        (BLOCK, (312, 212), [1, 1, 1, 1, 1]),  # deep inside
        (BLOCK, (300, 212), [1, 1, 1, 0, 1]),  # Fig. 3(e): on the left edge, 4 bits
        (BLOCK, (300, 200), [1, 0, 1, 0, 1]),  # the top-left corner, 3 bits
        (rect(200, 260, 300, 303), (301, 200), [1, 0, 1, 0, 0]),  # the end of a 4-px bar
        (BLOCK, (299, 212), [0, 0, 0, 0, 1]),  # Fig. 3(f): just outside, 1 bit
        (BLOCK, (290, 212), [0, 0, 0, 0, 0]),  # further out, none
    ],
    ids=["5", "4-fig3e", "3", "2", "1-fig3f", "0"],
)
def test_fig3ef_bits_and_actions(block, point, bits):
    np.testing.assert_array_equal(feature_bits(block, point), bits)
    state, action, got = state_action([stack(block)], point)
    assert (state, action) == (1, sum(bits))
    np.testing.assert_array_equal(got, bits)


def test_feature_bits_shift_each_field_in_the_named_direction():
    probe = rect(240, 240, 320, 320)  # one pixel: a field tests it only where it is the centre
    for name, (du, dv) in zip(attention.BIT_NAMES, attention.BIT_OFFSETS, strict=True):
        bits = feature_bits(probe, (320 - du * SHIFT, 240 - dv * SHIFT))
        assert bits.tolist() == [n == name for n in attention.BIT_NAMES], name
    assert attention.BIT_NAMES == ("centre", "up", "down", "left", "right")
    assert attention.BIT_OFFSETS[1] == (0, -1)  # up is towards row 0


# ----- state_action ----------------------------------------------------------------------------


def test_state_is_the_highest_stack_in_the_field():
    low = stack(rect(200, 225, 300, 325))
    tall = stack(rect(200, 225, 340, 365), rect(200, 225, 340, 365))
    point = (326, 212)  # sees both stacks
    state, _, bits = state_action([low, tall], point)
    assert state == 2 and state_action([tall, low], point)[0] == 2
    np.testing.assert_array_equal(bits, feature_bits(tall.support, point))
    assert state_action([low], point)[0] == 1
    assert state_action([low, tall], (285, 212))[0] == 1  # the tall stack is out of view


def test_empty_field_is_state_zero_action_zero():
    state, action, bits = state_action([stack(BLOCK)], (100, 100))
    assert (state, action) == (0, 0) and not bits.any()
    assert state_action([], (320, 240))[:2] == (0, 0)


def test_state_uses_the_top_and_the_bits_the_support():
    top, support = rect(200, 225, 300, 325), rect(210, 215, 310, 315)
    surface = Surface(1, top, support)
    state, action, _ = state_action([surface], (300, 200))  # sees the top, not the support
    assert (state, action) == (1, 0)


def test_surface_checks_its_masks():
    with pytest.raises(ValueError, match="height"):
        Surface(0, BLOCK, BLOCK)
    with pytest.raises(ValueError, match="shape"):
        Surface(1, BLOCK, BLOCK[:10])


# ----- search --------------------------------------------------------------------------------

SCENES = {
    "single": [stack(BLOCK)],
    "adjacent": [stack(rect(200, 225, 300, 325)), stack(rect(205, 230, 333, 358))],
    "stack2": [
        stack(rotated(200, 200, 26, 10), rotated(203, 198, 26, 25)),
        stack(rotated(350, 250, 27, 40)),
        stack(rotated(390, 250, 25, 0)),
    ],
    "stack3": [
        stack(rect(100, 125, 100, 125), rect(102, 127, 101, 126), rect(101, 126, 103, 128)),
        stack(rotated(400, 300, 26, 30), rotated(404, 301, 26, 35)),
        stack(rotated(250, 350, 26, 60)),
    ],
    "corner": [stack(rect(0, 25, 0, 25)), stack(rotated(625, 465, 27, 20))],
}
STEP = 2


def field_inside_image(point: tuple[int, int]) -> bool:
    u, v = point
    half = FIELD // 2
    return (
        u - half - SHIFT >= 0
        and u - half + FIELD - 1 + SHIFT <= W - 1
        and v - half - SHIFT >= 0
        and v - half + FIELD - 1 + SHIFT <= H - 1
    )


@pytest.mark.parametrize("name", SCENES)
def test_search_finds_every_admitted_pair(name):
    surfaces = SCENES[name]
    pairs = admitted_pairs(surfaces, step=STEP)
    assert (0, 0) in pairs and any(s > 0 for s, _ in pairs)
    assert all(s < MAX_HEIGHT for s, _ in pairs)
    for pair in sorted(pairs):
        found = search([pair], surfaces, step=STEP)
        assert found is not None, pair
        state, action, bits = state_action(surfaces, found.point)
        assert (found.state, found.action, found.rank) == (*pair, 0)
        assert (state, action) == pair
        np.testing.assert_array_equal(found.bits, bits)
        assert field_inside_image(found.point)
        assert all((c - FIELD // 2 - SHIFT) % STEP == 0 for c in found.point)  # on the grid


@pytest.mark.parametrize("name", SCENES)
def test_one_scene_answers_every_question_as_fresh_ones_do(name):
    # the play loop asks one Scene for its pairs, then searches it again and again
    surfaces = SCENES[name]
    scene = attention.Scene(surfaces, step=STEP)
    pairs = sorted(admitted_pairs(surfaces, step=STEP))
    assert sorted(scene.admitted_pairs()) == pairs
    for ranked in [pairs, pairs[::-1], *([p] for p in pairs), [(1, 0), (0, 0)]]:
        found, fresh = scene.search(ranked), search(ranked, surfaces, step=STEP)
        assert (found.point, found.state, found.action, found.rank) == (
            fresh.point,
            fresh.state,
            fresh.action,
            fresh.rank,
        )
        np.testing.assert_array_equal(found.bits, fresh.bits)


@pytest.mark.parametrize("name", ["adjacent", "stack3"])
def test_search_maps_agree_with_state_action_at_every_candidate(name):
    surfaces = SCENES[name]
    scene = attention.Scene(surfaces, None, 3)
    states = 0
    for h in scene.support:
        points, bits, actions = scene.actions(h)
        for point, b, a in zip(points.tolist(), bits, actions, strict=True):
            state, action, expected = state_action(surfaces, point)
            assert (state, action) == (h, a), point
            np.testing.assert_array_equal(b, expected)
        states += len(points)
    grid = itertools.product(scene.vs[scene.rows], scene.us[scene.cols])
    n_stacked = sum(state_action(surfaces, (u, v))[0] > 0 for v, u in grid)
    assert states == n_stacked > 0


@pytest.mark.parametrize("name", ["single", "stack2"])
def test_admitted_pairs_agree_with_a_brute_force_scan(name):
    surfaces, step = SCENES[name], 5
    lo = FIELD // 2 + SHIFT
    brute = set()
    for v in range(lo, H - FIELD + FIELD // 2 - SHIFT + 1, step):
        for u in range(lo, W - FIELD + FIELD // 2 - SHIFT + 1, step):
            state, action, _ = state_action(surfaces, (u, v))
            if state < MAX_HEIGHT:
                brute.add((state, action))
    assert admitted_pairs(surfaces, step=step) == brute


def test_pairs_not_admitted_return_none():
    surfaces = SCENES["stack3"]
    pairs = admitted_pairs(surfaces, step=STEP)
    everything = {(s, a) for s in range(MAX_HEIGHT + 2) for a in range(6)}
    missing = everything - pairs
    assert {(3, 5), (4, 5), (0, 1)} <= missing  # no placing on a full tower; table: action 0
    for pair in sorted(missing):
        assert search([pair], surfaces, step=STEP) is None, pair
    assert search([], surfaces) is None
    assert (1, 2) not in admitted_pairs(SCENES["single"], step=1)  # a present state, exhausted
    assert search([(1, 2)], SCENES["single"]) is None
    assert search([(1, 5)], []) is None and search([(0, 0)], []) is not None


def test_search_respects_the_ranking():
    surfaces = SCENES["stack2"]
    found = search([(3, 5), (1, 4), (1, 5), (0, 0)], surfaces)
    assert (found.rank, found.state, found.action) == (1, 1, 4)
    found = search([(2, 5), (1, 4)], surfaces)
    assert (found.rank, found.state, found.action) == (0, 2, 5)
    found = search([(0, 1), (0, 0), (2, 5)], surfaces)
    assert (found.rank, found.state, found.action) == (1, 0, 0)


def test_search_prefers_deep_points_for_five_bits_and_near_ones_for_zero():
    surfaces = [stack(BLOCK)]
    deep = search([(1, 5)], surfaces)
    assert abs(deep.point[0] - 312.5) <= 1 and abs(deep.point[1] - 212.5) <= 1
    near = search([(1, 0)], surfaces)
    distance = max(
        300 - near.point[0], near.point[0] - 325, 200 - near.point[1], near.point[1] - 225
    )
    assert SHIFT < distance <= SHIFT + 3  # just beyond where a shifted field would see it


def test_floor_search_respects_the_floor_mask():
    surfaces = SCENES["stack2"]
    found = search([(0, 0)], surfaces)
    assert state_action(surfaces, found.point)[0] == 0 and field_inside_image(found.point)
    allowed = rect(380, 440, 500, 600)
    found = search([(0, 0)], surfaces, floor_mask=allowed)
    u, v = found.point
    assert allowed[v, u] and state_action(surfaces, found.point)[0] == 0
    nothing = np.zeros(IMAGE_HW, dtype=bool)
    assert search([(0, 0)], surfaces, floor_mask=nothing) is None
    assert (0, 0) not in admitted_pairs(surfaces, floor_mask=nothing)
    covered = rect(180, 220, 180, 220)  # allowed only where a stack shows in every field
    assert search([(0, 0), (1, 5)], surfaces, floor_mask=covered).state == 1


def test_floor_mask_does_not_restrict_stacks():
    surfaces = SCENES["single"]
    nothing = np.zeros(IMAGE_HW, dtype=bool)
    assert admitted_pairs(surfaces, nothing) == admitted_pairs(surfaces) - {(0, 0)}


def test_free_points_start_at_the_free_point_and_keep_their_spacing():
    surfaces = SCENES["stack2"]
    allowed = rect(150, 330, 200, 440)
    scene = attention.Scene(surfaces, allowed)
    points = scene.free_points(12, 15.0)
    assert points[0] == scene.free_point()
    assert len(points) == 12
    for i, p in enumerate(points):
        u, v = p
        assert allowed[v, u] and state_action(surfaces, p)[0] == 0  # free floor, allowed
        assert all(np.hypot(p[0] - q[0], p[1] - q[1]) >= 15.0 for q in points[:i])
    centre = np.argwhere(allowed).mean(axis=0)[::-1]  # (u, v)
    distances = [np.hypot(*(np.array(p) - centre)) for p in points]
    assert min(np.diff(distances)) >= -1e-9  # nearest the centre of the allowed area first
    nothing = np.zeros(IMAGE_HW, dtype=bool)
    assert attention.Scene(surfaces, nothing).free_points(5, 10.0) == []
