"""Scene pieces: a wall walked through, a bar hit by the head, leaving an area, an object not carried."""

import numpy as np
import pytest

from mic_sim.sim import Area, Barrier, CarriedObject, Scene, SimulationCheck, Wall
from mic_sim.sim.calibration import open_calibration
from mic_sim.sim.synthetic import squat, walk_through

# Open thresholds: only the scene's discrete verdicts can fail these (the gliding motion skates).
OPEN = open_calibration()


@pytest.fixture(scope="module")
def walk():
    return walk_through(40, speed=1.0, start_z=0.0)  # pelvis z from 0 to ~2 m along +z


def test_wall_in_the_way_is_a_collision(walk):
    far = SimulationCheck(scene=Wall(plane=(0.0, 0.0, 1.0, -5.0)), calibration=OPEN)(walk[None])[0]
    assert far.reason == "ok", far.reason
    res = SimulationCheck(scene=Wall(plane=(0.0, 0.0, 1.0, -1.0)), calibration=OPEN)(walk[None])[0]
    assert res.reason == "collision:wall" and not res.passed
    assert res.diagnostics["penetration:wall"].max() > 0.002
    assert res.tracked_joints[-1, 0, 2] < 1.0 < walk[-1, 0, 2]  # the simulated body was stopped


def test_barrier_hits_the_head_but_not_when_high(walk):
    low = SimulationCheck(scene=Barrier(z=1.0, height=1.5), calibration=OPEN)(walk[None])[0]
    assert low.reason == "collision:barrier"
    high = SimulationCheck(scene=Barrier(z=1.0, height=2.2), calibration=OPEN)(walk[None])[0]
    assert high.reason == "ok"


def test_area_and_per_motion_scenes(walk):
    inside = squat(40, depth=0.3)
    check = SimulationCheck(scene=[Area(hx=1.0, hz=1.0), Area(hx=1.0, hz=1.0), None], calibration=OPEN)
    res = check(np.stack([walk, inside, walk]))
    assert [r.reason for r in res] == ["left-area", "ok", "ok"]


def test_carried_object_not_reached_is_not_delivered():
    x = squat(30, depth=0.2)
    obj = CarriedObject(p0=(1.5, 0.9, 1.5), p1=(1.5, 0.9, 3.0))
    res = SimulationCheck(scene=Scene((obj,)), calibration=OPEN)(x[None])[0]
    assert res.reason == "not-delivered"
    assert res.diagnostics["stats"]["delivery_error"] > 1.0
    assert res.diagnostics["object_pos"].shape == (30, 3)
