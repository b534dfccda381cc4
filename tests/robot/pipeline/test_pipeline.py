"""Perception, memory and attention together on rendered scenes (paper §III-A)."""

import numpy as np
import pytest

from jaxcur.robot.backends.sim import Sim, SimCamera, calibrate_sim
from jaxcur.robot.pipeline import attention, memory
from jaxcur.robot.pipeline.perception import detect
from jaxcur.robot.simtools import scenes


@pytest.fixture(scope="module")
def rig():
    sim = Sim()
    yield sim, SimCamera(sim), calibrate_sim(sim)
    sim.close()


def test_attention_finds_every_pair_a_rendered_scene_admits(rig):
    sim, camera, calibration = rig
    rng = np.random.default_rng(11)
    found_on_stacks = 0
    for _ in range(4):
        layout = scenes.random_scene(sim, rng)
        model = scenes.layout_model(layout, sim.block_poses())
        model, outcome = memory.refresh(model, detect(camera.snapshot()), calibration)
        assert outcome.missing == () and outcome.moved == ()
        surfaces = memory.surfaces(model, calibration)
        admitted = attention.admitted_pairs(surfaces, step=2)
        assert (0, 0) in admitted
        for pair in sorted(admitted):
            placement = attention.search([pair], surfaces)
            assert placement is not None, pair
            state, action, bits = attention.state_action(surfaces, placement.point)
            assert (state, action) == pair == (placement.state, placement.action)
            assert np.array_equal(bits, placement.bits)
            found_on_stacks += state > 0
    assert found_on_stacks > 10
