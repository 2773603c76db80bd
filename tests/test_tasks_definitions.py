"""Benchmark task definitions: frozen data, determinism, per-task C.Err / success at the thresholds."""

import json

import numpy as np
import pytest

from mic_sim.bench.tasks import (
    HOI1_ROWS,
    TASKS,
    SceneSpec,
    bar_placement,
    freeze_task_data,
    get_task,
    load_task_data,
    reference_wall,
    sample_seeds,
    write_task_data,
)
from mic_sim.constraints import FootSkatingCriterion, ObjectiveConstraint, SuccessCriterion


def base_motion(samples, t=196):
    """Standing still: head 1.6 m, feet on the floor, all joints near the origin."""
    j = np.zeros((len(samples), t, 22, 3))
    j[..., 1] = 0.9
    j[:, :, 15, 1] = 1.6
    j[:, :, [10, 11], 1] = 0.0
    return j, np.array([s.length for s in samples])


def test_shipped_task_data_and_counts():
    data = load_task_data()
    assert len(data["hsi1"]) == 544 and len(data["open_set"]) >= 32
    assert all(40 <= r["length"] <= 196 for r in data["hsi1"])
    assert all(r["length"] >= 60 for r in data["open_set"])
    assert get_task("HSI-1").n_for("default") == 128 and get_task("hsi1").n_for("full") == 544
    assert len(get_task("hsi1").samples(protocol="full")) == 544
    for name in ("hsi2", "hsi3", "geo1", "hoi1"):
        assert len(get_task(name).samples()) == 32
    with pytest.raises(ValueError, match="unknown task"):
        get_task("hsi9")
    with pytest.raises(ValueError, match="n must be"):
        get_task("hoi1").samples(33)


def test_samples_deterministic_and_shared_prompts():
    for name in TASKS:
        t = get_task(name)
        a, b, c = t.samples(8, seed=0), t.samples(8, seed=0), t.samples(8, seed=1)
        assert [s.prompt for s in a] == [s.prompt for s in b] == [s.prompt for s in c]
        assert [s.seed for s in a] == [s.seed for s in b] != [s.seed for s in c]
        assert len(set(s.seed for s in a)) == 8
        kinds = [type(x) for x in a[0].constraints]
        assert issubclass(kinds[0], ObjectiveConstraint) and SuccessCriterion in kinds
        assert FootSkatingCriterion in kinds
        assert a[0].constraints[1].surrogate() is a[0].constraints[0]
    # the open-set tasks share their prompts and lengths
    p = [[(s.prompt, s.length) for s in get_task(n).samples(32)] for n in ("hsi2", "hsi3", "geo1")]
    assert p[0] == p[1] == p[2]
    np.testing.assert_array_equal(sample_seeds(4, 0), sample_seeds(4, 0))


def test_hoi1_reference_rows():
    s = get_task("hoi1").samples(32)
    assert s[9].prompt == HOI1_ROWS[1][0] and s[9].length == 176
    np.testing.assert_allclose(s[9].targets["p1"], [2, 0.5, 0.2])
    np.testing.assert_allclose(s[31].targets["p0"], [0, 0.8, 0.2])
    assert s[31].length == 152 and s[23].length == 192 and s[22].length == 196


def test_geo1_walls_are_the_reference_draw():
    for s in get_task("geo1").samples(32):
        a, b, c, d = s.targets["plane"]
        np.testing.assert_allclose(s.targets["plane"], reference_wall(s.seed))
        assert a == 1 and b == 0
        assert abs(d) / np.hypot(a, c) < 3.0  # tangent to a circle of radius r < 3
    # the draw itself: r = 3 u1, theta = 2 pi u2, wall tangent at (x0, z0)
    rng = np.random.default_rng(7)
    r, th = 3 * rng.random(), 2 * np.pi * rng.random()
    x0, z0 = r * np.cos(th) + 1e-5, r * np.sin(th)
    pl = reference_wall(7)
    assert x0 * pl[0] + z0 * pl[2] + pl[3] == pytest.approx(0.0, abs=1e-9)


def test_hsi1_c_err_and_success_at_threshold():
    t = get_task("hsi1")
    s = t.samples(4)
    j, lens = base_motion(s)
    for i, smp in enumerate(s):
        L = smp.length
        h = smp.targets["head_heights"]
        j[i, 0, 15, 1], j[i, L // 2, 15, 1], j[i, L - 1, 15, 1] = h[0], h[1] + 0.049, h[2] - 0.049
    j[3, s[3].length // 2, 15, 1] += 0.002  # 0.051 off -> fails
    np.testing.assert_array_equal(t.success(j, lens, s), [True, True, True, False])
    np.testing.assert_allclose(t.c_err(j, lens, s), [0.098 / 3] * 3 + [0.1 / 3], atol=1e-6)


def test_hsi2_success_at_threshold():
    t = get_task("hsi2")
    s = t.samples(3)
    j, lens = base_motion(s)
    for i, smp in enumerate(s):
        j[i, smp.length // 2, 15, 1] = 0.5 + [0.0, 0.149, 0.151][i]
    np.testing.assert_array_equal(t.success(j, lens, s), [True, True, False])
    np.testing.assert_allclose(t.c_err(j, lens, s), [0.0, 0.149 / 3, 0.151 / 3], atol=1e-7)


def test_hsi3_success_at_threshold():
    t = get_task("hsi3")
    s = t.samples(3)
    j, lens = base_motion(s)
    j[1, 5, 20, 0] = 1.049
    j[2, 5, 20, 2] = -1.051
    np.testing.assert_array_equal(t.success(j, lens, s), [True, True, False])
    c = t.c_err(j, lens, s)
    assert c[0] == 0 and c[1] == pytest.approx(0.049 / (lens[1] * 22) / 4)
    # the padding frames count only with all_frames (reference protocol)
    j[0, lens[0]:, :, 0] = 5.0
    assert t.success(j, lens, s)[0]
    assert not get_task("hsi3", all_frames=True).success(j, lens, s)[0]


def test_geo1_success_and_relaxation():
    t = get_task("geo1")
    s = t.samples(3)
    j, lens = base_motion(s)
    for i, smp in enumerate(s):
        a, _, c, d = smp.targets["plane"]
        n = np.array([a, 0.0, c]) / np.hypot(a, c)
        p = -d * np.array([a, 0.0, c]) / (a * a + c * c)  # foot of the origin on the wall
        off = [0.0, 0.049, 0.051][i]
        tang = np.array([-n[2], 0.0, n[0]])
        j[i, :, 20] = p + off * n + np.linspace(-0.5, 0.5, 196)[:, None] * tang + [0, 1.0, 0]
    np.testing.assert_array_equal(t.success(j, lens, s), [True, True, False])
    np.testing.assert_allclose(t.c_err(j, lens, s), [0.0, 0.049, 0.051], atol=1e-6)
    # relaxation: a wrist on some other vertical plane is mapped onto the target wall
    k, _ = base_motion(s)
    k[:, :, 20] = np.stack([np.full(196, 0.4), np.full(196, 1.0), np.linspace(-1, 1, 196)], 1)
    assert (t.c_err(k, lens, s) > 0.05).any()
    np.testing.assert_allclose(t.c_err(t.relax(k, lens, s), lens, s), 0.0, atol=1e-5)
    np.testing.assert_array_equal(t.postprocess(k, lens, s), k.astype(np.float32))  # relaxation off
    on = get_task("geo1", relaxation=True)
    np.testing.assert_allclose(on.c_err(on.postprocess(k, lens, s), lens, s), 0.0, atol=1e-5)
    assert not get_task("hsi3", relaxation=True).relaxation  # only GEO-1 / HOI-1 relax


def test_hoi1_success_at_threshold_and_relaxation():
    t = get_task("hoi1")
    s = t.samples(3)
    j, lens = base_motion(s)
    for i, smp in enumerate(s):
        off = np.array([0.0, 0.0, [0.0, 0.049, 0.051][i]])
        j[i, 0, 20] = smp.targets["p0"] + off
        j[i, smp.length - 1, 20] = smp.targets["p1"]
    np.testing.assert_array_equal(t.success(j, lens, s), [True, True, False])
    np.testing.assert_allclose(t.c_err(j, lens, s), [0, 0.049 / np.sqrt(2), 0.051 / np.sqrt(2)], atol=1e-6)
    # a delivery along a turned direction (same centre, same distance) is fixed by the relaxation
    k, _ = base_motion(s)
    for i, smp in enumerate(s):
        p0, p1 = smp.targets["p0"], smp.targets["p1"]
        c = (p0 + p1) / 2
        half = np.linalg.norm((p1 - p0)[[0, 2]]) / 2
        k[i, 0, 20] = [c[0], p0[1], c[2] - half]
        k[i, smp.length - 1, 20] = [c[0], p1[1], c[2] + half]
    assert (t.c_err(k, lens, s) > 0.3).all()
    np.testing.assert_allclose(t.c_err(t.relax(k, lens, s), lens, s), 0.0, atol=1e-5)


def test_batch_mismatch_is_a_clear_error():
    t = get_task("hsi3")
    s = t.samples(3)
    j, lens = base_motion(s[:2])
    with pytest.raises(ValueError, match="2 motions for 3 samples"):
        t.c_err(j, lens, s)


def test_bar_placement_policy():
    j = np.zeros((100, 22, 3))
    j[:, 0, 2] = np.linspace(0, 5, 100)  # walking along +z
    j[:, 0, 1] = 0.9
    x, z, yaw = bar_placement(j, 100)
    assert x == 0 and z == pytest.approx(5 * 50 / 99)
    # the bar runs along x (yaw 0 or pi), across the walk
    assert abs(np.sin(yaw)) < 1e-9
    j2 = np.zeros((60, 22, 3))
    j2[:, 0, 0] = np.linspace(0, 3, 60)  # walking along +x: bar along z
    assert abs(np.cos(bar_placement(j2)[2])) < 1e-9
    still = np.zeros((30, 22, 3))
    still[:, 1, 0], still[:, 2, 0] = 0.1, -0.1  # hips along x: facing z, bar along x
    assert abs(np.sin(bar_placement(still)[2])) < 1e-9


def test_scene_specs_build_sim_scenes():
    pytest.importorskip("mujoco")
    from mic_sim.sim import scenes as S

    j = np.zeros((80, 22, 3))
    j[:, 0, 2] = np.linspace(0, 4, 80)
    s2 = get_task("hsi2").samples(1)[0]
    bar = get_task("hsi2").scene(s2, j)
    assert isinstance(bar, S.Barrier) and bar.height == 1.0
    assert bar.z == pytest.approx(j[min(s2.length, 80) // 2, 0, 2], abs=1e-9)
    assert isinstance(get_task("hsi3").scene(get_task("hsi3").samples(1)[0]), S.Area)
    w = get_task("geo1").scene(get_task("geo1").samples(1)[0])
    assert isinstance(w, S.Wall) and len(w.plane) == 4
    o = get_task("hoi1").scene(get_task("hoi1").samples(1)[0])
    assert isinstance(o, S.CarriedObject) and o.mass == 1.0 and o.tolerance == 0.10
    assert get_task("hsi1").scene(get_task("hsi1").samples(1)[0]) is None  # floor only
    with pytest.raises(ValueError):
        SceneSpec("cave").build()


class Result:
    def __init__(self, passed, tracked, score=0.0):
        self.passed, self.reason, self.score, self.diagnostics, self.tracked_joints = (
            passed, "ok" if passed else "fell", score, {}, tracked)


def test_passes_needs_sim_pass_and_success_on_tracked_motion():
    t = get_task("hsi3")
    s = t.samples(3)
    j, lens = base_motion(s)
    scenes = []

    def make_check(scene):
        scenes.append(scene)
        k = len(scenes) - 1

        def check(joints, lengths):
            tracked = joints[0].copy()
            if k == 2:
                tracked[3, 0, 0] = 1.5  # the simulated body leaves the area
            return [Result(k != 1, tracked)]

        return check

    passed, results = t.passes(j, lens, s, make_check=make_check)
    np.testing.assert_array_equal(passed, [True, False, False])
    assert len(results) == 3 and len(scenes) == 3


def fake_dataset(root, n=80):
    rng = np.random.default_rng(0)
    joints, feats, ids, caps = [], [], [], []
    for k in range(n):
        t = int(rng.integers(61, 120))
        j = np.zeros((t + 1, 22, 3), np.float32)
        j[:, 15, 1] = 1.5 + 0.1 * np.sin(np.arange(t + 1) / 7 + k)
        j[:, 0, 2] = np.linspace(0, 2, t + 1)
        joints.append(j)
        feats.append(np.zeros((t, 263), np.float32))
        ids.append(f"fake/{k:03d}")
        verb = "walks forward" if k % 2 else "waves"
        caps.append({"id": ids[-1], "split": "test",
                     "captions": [f"a person {verb} {k}.", f"someone {verb}."]})
    off = np.cumsum([0] + [len(x) for x in joints])
    foff = np.cumsum([0] + [len(x) for x in feats])
    np.savez(root / "test.npz", joints=np.concatenate(joints), features=np.concatenate(feats), offsets=off,
             feat_offsets=foff, ids=np.array(ids), mirrored=np.zeros(n, bool), sources=np.array(["fake"] * n),
             takes=np.array(ids))
    (root / "captions.jsonl").write_text("".join(json.dumps(c) + "\n" for c in caps))


def test_freeze_from_a_dataset_is_deterministic(tmp_path):
    fake_dataset(tmp_path)
    a = freeze_task_data(tmp_path, n_hsi1=50, n_open=16)
    b = freeze_task_data(tmp_path, n_hsi1=50, n_open=16)
    assert a == b and len(a["hsi1"]) == 50 and len(a["open_set"]) == 16
    assert all("walks" in r["caption"] for r in a["open_set"])
    r = a["hsi1"][0]
    k = int(r["id"].split("/")[1])
    h = 1.5 + 0.1 * np.sin(np.array([0, r["length"] // 2, r["length"] - 1]) / 7 + k)
    np.testing.assert_allclose(r["targets"], h, atol=1e-5)
    path = write_task_data(a, tmp_path / "t.json")
    assert load_task_data(path) == json.loads(json.dumps(a))
    t = get_task("hsi1", data=load_task_data(path))
    assert t.samples(3)[0].prompt == r["caption"]
    with pytest.raises(ValueError, match="walking-type"):
        _too_few(tmp_path)


def _too_few(root):
    lines = [json.loads(x) for x in (root / "captions.jsonl").read_text().splitlines()]
    for rec in lines:
        rec["captions"] = [c.replace("walks", "waves") for c in rec["captions"]]
    (root / "captions.jsonl").write_text("".join(json.dumps(c) + "\n" for c in lines))
    freeze_task_data(root)


def test_simulation_criterion_added_on_request():
    from mic_sim.constraints import CompositeObjective, SimulationCheckCriterion

    s = get_task("geo1").samples(2, simulation=True)[0]
    sim = [c for c in s.constraints if isinstance(c, SimulationCheckCriterion)]
    assert len(sim) == 1 and isinstance(sim[0].surrogate(), CompositeObjective)
    plain = get_task("geo1").samples(2)[0].constraints
    assert not any(isinstance(c, SimulationCheckCriterion) for c in plain)
    obj = get_task("geo1").objective_for(get_task("geo1").samples(3))
    assert obj.plane.shape == (3, 4)


def test_sample_seeds_prefix_stable_and_distinct():
    a, b = sample_seeds(32, 5), sample_seeds(544, 5)
    np.testing.assert_array_equal(a, b[:32])
    assert len(set(b.tolist())) == 544 and b.min() >= 1 and b.max() < 2**31 - 1
    t = get_task("hsi1")
    assert [s.seed for s in t.samples(32)] == [s.seed for s in t.samples(128)][:32]


def test_hsi2_bar_clearance_is_an_opt_in_objective():
    plain = get_task("hsi2").samples(1)[0]
    assert not any(c.name == "hsi2-bar-clearance" for c in plain.constraints)
    opted = get_task("hsi2", bar_clearance=10.0, bar_margin=0.12).samples(1)[0]
    bar = [c for c in opted.constraints if c.name == "hsi2-bar-clearance"]
    assert len(bar) == 1 and bar[0].kind == "objective" and bar[0].weights == [10.0]
    assert bar[0].parts[0].body_radius == 0.12
    # C.Err and task success stay the reference's (head and feet terms only)
    assert [type(c).__name__ for c in plain.constraints if c.kind == "objective"] == ["OverheadBarrier"]


def test_geo1_wall_scene_and_revision_in_the_cell_hash():
    from mic_sim.bench.grid import BenchConfig
    from mic_sim.bench.tasks import WALL_OFFSET

    s = get_task("geo1").samples(1)[0]
    assert s.scene.kind == "wall" and s.scene.params["offset"] == WALL_OFFSET == 0.05
    assert s.scene.params["exempt"] == ["g_hand_l"]
    cfg = BenchConfig(protocol="cpu")
    assert cfg.cell_config("GEO-1", "mic")["task_revision"] == 2
    # revision 1 adds nothing, so the cells of the other tasks keep their hashes
    assert "task_revision" not in cfg.cell_config("HSI-3", "mic")
