"""The teacher (paper §IV-B: a human put back blocks that fell off the table and moved
blocks the arm could not grasp), as the play loop's policy for calling one.

The teacher's hand is the rig's: a person at a real rig, `Sim.set_block` on the stand-in.
Without one the loop stops and asks for help (`TeacherNeededError`) or, for a jam, lets
the choice fall through to the next-ranked pair.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from jaxcur.robot.pipeline.attention import Scene
from jaxcur.robot.pipeline.memory import CalibrationLike, WorldModel

Hand = Callable[[str, float, float], None]  # puts block `colour` on the floor at (x, y)
STRAY_MARGIN = 0.03  # metres beyond the play area where a top block counts as a stray


class TeacherNeededError(RuntimeError):
    """The scene needs a teacher who is not there, or who has no free floor to use."""


@dataclasses.dataclass
class Teacher:
    """When and where the teacher moves a block; each move is logged as an intervention.

    hand: the rig's teacher (None: there is none). calibration: the camera's, to turn
    attention's free-floor pixel into a table point. play_area: |x|, |y| limits, metres.
    """

    hand: Hand | None
    calibration: CalibrationLike
    play_area: tuple[float, float]

    def return_strays(
        self,
        model: WorldModel,
        scene_of: Callable[[WorldModel], Scene],
        interventions: list[dict],
    ) -> bool:
        """Puts every top block that fell out of the play area back on free floor; returns
        whether any was moved (the loop then looks again).

        Raises:
          TeacherNeededError: a block is out and there is no teacher or no free floor.
        """
        ax, ay = self.play_area
        strays = [
            c
            for c in model.tops()
            if abs(model.blocks[c].x) > ax + STRAY_MARGIN
            or abs(model.blocks[c].y) > ay + STRAY_MARGIN
        ]
        for colour in strays:
            if self.hand is None:
                raise TeacherNeededError(
                    f"block {colour} left the play area; put it back on the table"
                )
            spot = self.put(scene_of(model), colour, "teacher_return", interventions)
            if spot is None:
                raise TeacherNeededError(
                    f"block {colour} left the play area and there is no free floor"
                )
            moved = dataclasses.replace(model.blocks[colour], x=spot[0], y=spot[1])
            model = dataclasses.replace(model, blocks={**model.blocks, colour: moved})
        return bool(strays)

    def clear_jam(
        self,
        scene: Scene,
        jammed: tuple[str, ...],
        rng: np.random.Generator,
        interventions: list[dict],
    ) -> bool:
        """The teacher's nudge: when the agent's choice has a placement but every block it
        could pick is jammed against a neighbour, one of them (drawn from `rng`) is put on
        free floor. False when there is no teacher (the choice then falls through to the
        next-ranked pair), nothing is jammed, or there is no free floor."""
        if self.hand is None or not jammed:
            return False
        vetoed = sorted(set(jammed))
        colour = vetoed[int(rng.integers(len(vetoed)))]
        return self.put(scene, colour, "teacher_nudge", interventions) is not None

    def put(
        self, scene: Scene, colour: str, kind: str, interventions: list[dict]
    ) -> tuple[float, float] | None:
        """Has the teacher put `colour` on the free floor spot attention finds first (a
        (0, 0) placement) and logs it as `kind`. None, and nothing moved, if there is none."""
        spot = scene.search([(0, 0)])
        if spot is None or self.hand is None:
            return None
        x, y = (
            float(v) for v in self.calibration.pixel_to_table(np.asarray(spot.point, float), 0.0)
        )
        self.hand(colour, x, y)
        interventions.append({"kind": kind, "block": colour, "to": [round(x, 4), round(y, 4)]})
        return x, y
