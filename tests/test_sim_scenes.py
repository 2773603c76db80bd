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


def test_placed_pieces_share_one_model_and_match_per_placement_models(walk, monkeypatch):
    """Bars/walls that differ only in pose run in ONE batched rollout (pose set per world); the
    verdicts and scores equal those of a model compiled for each placement."""
    from mic_sim.sim import check as check_mod

    scenes = [Barrier(z=1.0, height=1.5), Barrier(x=0.4, z=1.2, height=1.5, yaw=0.3),
              Barrier(x=3.0, z=1.0, height=1.5, yaw=1.2), Wall(plane=(0.0, 0.0, 1.0, -1.0)),
              Wall(plane=(0.3, 0.0, 1.0, -6.0))]
    motions = np.stack([walk] * len(scenes))
    calls = []
    run_group = check_mod.SimulationCheck._run_group

    def counting(self, hm, pieces, members):
        calls.append(len(members))
        return run_group(self, hm, pieces, members)

    monkeypatch.setattr(check_mod.SimulationCheck, "_run_group", counting)
    shared = SimulationCheck(scene=scenes, calibration=OPEN)(motions)
    assert sorted(calls) == [2, 3]  # one rollout for the three bars, one for the two walls
    want = ["collision:barrier", "collision:barrier", "ok", "collision:wall", "ok"]
    assert [r.reason for r in shared] == want
    # the old path: every placement its own compiled model
    for cls in (Barrier, Wall):
        monkeypatch.setattr(cls, "canonical", lambda self: self)
    calls.clear()
    separate = SimulationCheck(scene=scenes, calibration=OPEN)(motions)
    assert sorted(calls) == [1] * len(scenes)
    for a, b in zip(shared, separate):
        assert a.reason == b.reason
        assert a.score == pytest.approx(b.score, rel=1e-6, abs=1e-9)


def test_object_support_holds_the_object_but_is_no_obstacle(walk):
    """The support column stands in the walking path (as HOI-1's p0 does, above the start's toes):
    the body walks through it, while the object, out of reach above the head, stays on it."""
    obj = CarriedObject(p0=(0.0, 1.95, 1.0), p1=(0.0, 1.95, 3.0))
    res = SimulationCheck(scene=Scene((obj,)), calibration=OPEN)(walk[None])[0]
    assert res.reason == "not-delivered", res.reason
    assert not any(k.startswith("penetration:object") for k in res.diagnostics)
    assert res.tracked_joints[-1, 0, 2] > 1.5  # not stopped by the column at z = 1
    np.testing.assert_allclose(res.diagnostics["object_pos"][-1], obj.p0, atol=0.02)  # still supported



def test_collision_extent_is_reported(walk):
    """A collision reports its largest depth and its extent (mean depth over frames / threshold)."""
    res = SimulationCheck(scene=Barrier(z=1.0, height=1.4), calibration=OPEN)(walk[None])[0]
    stats = res.diagnostics["stats"]
    assert res.reason == "collision:barrier"
    assert stats["collision_depth:barrier"] > OPEN.collision_depth
    depth = res.diagnostics["penetration:barrier"]
    expected = depth[1:].mean() / OPEN.collision_depth
    assert stats["collision_extent:barrier"] == pytest.approx(expected, rel=1e-5)


def test_a_wall_behind_the_plane_lets_the_touching_hand_rest_on_it():
    """GEO-1's wall: a left wrist exactly on the task plane puts the hand sphere and the forearm's end
    cap through a wall on that plane; with the wall 5 cm behind it and the left hand exempt the same
    pose passes, while a wall through the torso still stops the body."""
    x = squat(30, depth=0.05)
    wrist_x = float(x[:, 20, 0].max())  # left wrist (motion coords: +x is the body's left)
    plane = (-1.0, 0.0, 0.0, wrist_x)  # -x + wrist_x = 0: the wall x = wrist_x, pelvis on the +side
    on_plane = SimulationCheck(scene=Wall(plane=plane), calibration=OPEN)(x[None])[0]
    assert on_plane.reason == "collision:wall", on_plane.reason
    touching = Wall(plane=plane, offset=0.05, exempt=("g_hand_l",))
    res = SimulationCheck(scene=touching, calibration=OPEN)(x[None])[0]
    assert res.reason == "ok", res.reason
    through = Wall(plane=(-1.0, 0.0, 0.0, 0.05), offset=0.05, exempt=("g_hand_l",))
    res = SimulationCheck(scene=through, calibration=OPEN)(x[None])[0]
    assert res.reason == "collision:wall", res.reason
    with pytest.raises(ValueError, match="no geom"):
        SimulationCheck(scene=Wall(plane=plane, exempt=("g_nope",)), calibration=OPEN)(x[None])
