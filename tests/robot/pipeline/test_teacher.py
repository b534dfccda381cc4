"""The teacher's policy (paper §IV-B): strays go back to free floor, a jam is cleared."""

from __future__ import annotations

import numpy as np
import pytest

from jaxcur.robot.pipeline.attention import Placement
from jaxcur.robot.pipeline.memory import BlockBelief, WorldModel
from jaxcur.robot.pipeline.teacher import Teacher, TeacherNeededError


class Calibration:
    """1 mm a pixel, the image centre over the table's origin."""

    def pixel_to_table(self, uv, z):
        u, v = np.asarray(uv, float)
        return np.array([(u - 320) / 1000, (240 - v) / 1000])


class Scene:
    """Attention's scene, reduced to its free-floor search."""

    def __init__(self, point):
        self.point, self.asked = point, []

    def search(self, pairs):
        self.asked.append(list(pairs))
        if self.point is None:
            return None
        return Placement(self.point, 0, 0, np.zeros(5, bool), 0)


def model(**where):
    return WorldModel({c: BlockBelief(c, x, y, 0.0, 1, None, True) for c, (x, y) in where.items()})


def test_a_stray_goes_back_to_the_free_floor_attention_finds():
    moved = []
    teacher = Teacher(lambda *a: moved.append(a), Calibration(), (0.14, 0.1))
    scene = Scene((330, 230))
    interventions = []
    world = model(red=(0.3, 0.0), blue=(0.0, 0.0))
    assert teacher.return_strays(world, lambda m: scene, interventions)
    assert moved == [("red", 0.01, 0.01)]
    assert interventions == [{"kind": "teacher_return", "block": "red", "to": [0.01, 0.01]}]
    assert scene.asked == [[(0, 0)]]
    assert not teacher.return_strays(model(blue=(0.15, 0.1)), lambda m: scene, [])  # in margin


@pytest.mark.parametrize(
    ("hand", "point", "why"),
    [(None, (330, 230), "put it back"), (print, None, "no free floor")],
)
def test_a_stray_without_a_teacher_or_floor_stops_the_loop(hand, point, why):
    teacher = Teacher(hand, Calibration(), (0.14, 0.1))
    with pytest.raises(TeacherNeededError, match=why):
        teacher.return_strays(model(red=(0.0, -0.2)), lambda m: Scene(point), [])


def test_a_jam_is_cleared_by_moving_one_jammed_block():
    moved = []
    teacher = Teacher(lambda *a: moved.append(a[0]), Calibration(), (0.14, 0.1))
    interventions = []
    rng = np.random.default_rng(0)
    expected = sorted({"red", "green"})[int(np.random.default_rng(0).integers(2))]
    assert teacher.clear_jam(Scene((320, 240)), ("red", "green", "red"), rng, interventions)
    assert moved == [expected] and interventions[0]["kind"] == "teacher_nudge"
    assert not teacher.clear_jam(Scene((320, 240)), (), rng, [])  # nothing jammed
    assert not teacher.clear_jam(Scene(None), ("red",), rng, [])  # no free floor
    teacher.hand = None
    assert not teacher.clear_jam(Scene((320, 240)), ("red",), rng, [])  # no teacher
    assert moved == [expected]
