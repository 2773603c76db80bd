"""The lowmotion source in `mic-sim data prepare` (SOURCES.md §6): phases and their captions, the train-only
split, the build on the cut-down fixtures (tests/fixtures/lowmotion_mocap) and HSI-2's stand-low-stand in it.

``test_archive_build`` reads the whole archive from ``$MIC_SIM_MOCAP`` and is skipped without it.
"""

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from mic_sim.data.build import build_dataset
from mic_sim.data.captions import LOWMOTION_PHASES, lowmotion_captions, lowmotion_phases, swap_left_right
from mic_sim.data.process import MIN_FEATURE_ROWS, WINDOW, phase_spans, process_take
from mic_sim.data.sources import load_deepmimic_joints
from mic_sim.data.splits import split_for, split_of
from mic_sim.data.stitch import STITCHES

MOCAP = Path(__file__).parent / "fixtures" / "lowmotion_mocap"
LOW = MOCAP / "lowmotion"
DM_CHAR = LOW / "deepmimic/humanoid3d_character.txt"
DM_ROLL = LOW / "deepmimic/humanoid3d_roll.txt"
ARCHIVE_NAME = "lowmotion-crawl-duck-getup.tar.xz"
ALL_STEMS = {"0007_Crawling001", "0017_ParkourRoll001", "humanoid3d_crawl", "humanoid3d_getup_facedown",
             "humanoid3d_getup_faceup", "humanoid3d_roll", "139_09", "127_29", "77_14"}


# ---------------------------------------------------------------------------------------- split, phases

def test_lowmotion_takes_all_train_others_unchanged():
    takes = [f"lowmotion/sfu/{s}" for s in ALL_STEMS]
    assert {split_of(t) for t in takes} != {"train"}  # the hash alone would hold some out
    assert {split_for("lowmotion", t) for t in takes} == {"train"}
    for t in ("bandai/dataset-2_walk_normal_001", "cmu/07_01", "hdm05/HDM_bd_squat1Reps_001_120"):
        assert split_for("bandai", t) == split_of(t)


def test_phase_table_covers_every_clip_and_is_consistent():
    assert set(LOWMOTION_PHASES) == ALL_STEMS
    for stem, phases in LOWMOTION_PHASES.items():
        names = [p[0] for p in phases]
        assert len(names) == len(set(names)), stem
        for name, a, b, verbs in phases:
            assert b is None or b - a >= (MIN_FEATURE_ROWS + 1) / 20, (stem, name)
            assert b is None or (b - a) * 20 + 1 <= WINDOW, (stem, name)  # one window per phase
            assert len(verbs) >= 2
        assert lowmotion_phases(stem) == [(a, b, n) for n, a, b, _ in phases]
    caps = lowmotion_captions("0007_Crawling001", "crawl", np.random.default_rng(0))
    assert len(caps) == 4 and len(set(caps)) == 4 and all("crawl" in c for c in caps)
    right = lowmotion_captions("77_14", "sneak_right", np.random.default_rng(0))
    assert all("right" in c for c in right) and all("left" in swap_left_right(c) for c in right)
    with pytest.raises(KeyError):
        lowmotion_captions("139_09", "nope", np.random.default_rng(0))


def test_phase_spans_and_process_take_phases():
    # a segment starting 0.5 s into the file, 100 frames at 20 fps
    assert phase_spans(100, 0.5, 1.0, 3.0) == [(10, 51)]
    assert phase_spans(100, 0.5, 0.0, None) == [(0, 100)]
    assert phase_spans(100, 0.5, 4.0, 5.0) == []  # only 21 frames left in the segment
    joints, fps, _ = load_deepmimic_joints(DM_CHAR.read_bytes(), DM_ROLL.read_bytes())
    wins, info = process_take(joints, fps, phases=[(0.0, None, "all"), (0.0, 1.0, "short")])
    assert [(w.phase, w.mirrored, w.start) for w in wins] == [("all", False, 0), ("all", True, 0)]
    assert info["phases_without_window"] == ["short"]
    generic, _ = process_take(joints, fps)
    assert [w.phase for w in generic] == [None, None]
    np.testing.assert_array_equal(generic[0].joints, wins[0].joints)


# ------------------------------------------------------------------------------------------------ build

@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("lowmotion")
    build_dataset(MOCAP, out, workers=1, progress=False)
    return out


def test_build_lowmotion_fixtures(built):
    m = json.loads((built / "manifest.json").read_text())
    assert m["train_only_sources"] == ["lowmotion"]
    assert set(m["sources"]) == {"lowmotion"}
    assert m["sources"]["lowmotion"]["files_used"] == 3
    assert m["splits"]["val"]["clips"] == m["splits"]["test"]["clips"] == 0
    reasons = {Path(s["file"]).name: s["reason"] for s in m["skipped"]}
    assert reasons == {"humanoid3d_broken.txt": reasons["humanoid3d_broken.txt"]}
    assert reasons["humanoid3d_broken.txt"].startswith("DeepMimicError: motion file is not valid JSON")
    # the fixtures have no get-up clip: every stitch (data/stitch.py) is skipped, naming the missing piece
    assert m["stitched"] == []
    assert len(m["stitches_skipped"]) == len(STITCHES)
    assert all("humanoid3d_getup_facedown/get_up" in s["reason"] for s in m["stitches_skipped"])
    lines = [json.loads(s) for s in (built / "captions.jsonl").read_text().splitlines()]
    by_id = {r["id"]: r for r in lines}
    assert all(r["source"] == "lowmotion" and r["split"] == "train" for r in lines)
    assert len(lines) == 2 * m["totals"]["windows_before_mirroring"]
    phases = {(r["take"], r["phase"]) for r in lines}
    assert ("lowmotion/deepmimic/humanoid3d_roll", "roll") in phases
    assert ("lowmotion/sfu/0007_Crawling001", "crawl") in phases
    assert ("lowmotion/cmu/139_09", "duck") in phases
    crawl = by_id["lowmotion-sfu/0007_Crawling001/crawl/0090"]
    assert all("crawl" in c for c in crawl["captions"])
    lie = by_id["lowmotion-sfu/0007_Crawling001/lie_down/0218"]
    lie_m = by_id["lowmotion-sfu/0007_Crawling001/lie_down/0218M"]
    assert lie_m["captions"] == [swap_left_right(c) for c in lie["captions"]]
    assert any("left" in c for c in lie_m["captions"])
    z = np.load(built / "train.npz")
    assert set(z["sources"].tolist()) == {"lowmotion"}
    ids = z["ids"].tolist()
    k = ids.index("lowmotion-deepmimic/humanoid3d_roll/roll/0000")
    head = z["joints"][z["offsets"][k]: z["offsets"][k + 1], 15, 1]
    assert head[0] > 1.5 and head.min() < 0.5 and head[-1] > 1.5


def test_hsi2_data_support_sees_the_roll(built, capsys):
    from _scripts import benchmark_script

    mod = benchmark_script("hsi2_data_support")
    assert mod.main(["--data", str(built)]) == 0
    out = capsys.readouterr().out
    assert "clips that go from head > 1.5 m to < 0.5 m and back up: 1" in out
    assert "lowmotion-deepmimic/humanoid3d_roll/roll/0000" in out


def test_deepmimic_motion_without_character_is_skipped(tmp_path):
    mocap = tmp_path / "mocap"
    (mocap / "lowmotion/deepmimic").mkdir(parents=True)
    shutil.copy(DM_ROLL, mocap / "lowmotion/deepmimic" / DM_ROLL.name)
    m = build_dataset(mocap, tmp_path / "out", workers=1, progress=False)
    assert [s["reason"] for s in m["skipped"]] == [
        "no DeepMimic character file (humanoid3d_character.txt) in its folder"]
    # a corrupt character file: each of its motions is skipped with the reason, the build goes on
    (mocap / "lowmotion/deepmimic/humanoid3d_character.txt").write_text('{"Skeleton": {"Joints": [')
    m = build_dataset(mocap, tmp_path / "out2", workers=1, progress=False)
    assert [s["reason"].split(":")[0] for s in m["skipped"]] == ["DeepMimicError"]
    assert "character file is not valid JSON" in m["skipped"][0]["reason"]


# ---------------------------------------------------------------------------------------- whole archive

def _archive():
    d = os.environ.get("MIC_SIM_MOCAP")
    if not d or not (Path(d) / ARCHIVE_NAME).is_file():
        pytest.skip(f"the real archive: set MIC_SIM_MOCAP to a folder holding {ARCHIVE_NAME}")
    return Path(d) / ARCHIVE_NAME


def test_archive_build(tmp_path):
    mocap = tmp_path / "mocap"
    mocap.mkdir()
    (mocap / ARCHIVE_NAME).symlink_to(_archive())
    m = build_dataset(mocap, tmp_path / "out", workers=1, progress=False)
    assert m["sources"]["lowmotion"]["files_used"] == 8
    # 127_29 (1.75 s, 34 frames at 20 fps) stays below the 40-row minimum
    assert [(Path(s["file"]).name, s["reason"].split(":")[0]) for s in m["skipped"]] == [
        ("127_29.bvh", "ValueError")]
    assert "too short" in m["skipped"][0]["reason"]
    # every stitch is built from the archive's pieces, each goes from standing to the floor and back up
    assert [r["take"] for r in m["stitched"]] == [f"lowmotion/stitched/{s.name}" for s in STITCHES]
    assert m["stitches_skipped"] == []
    z = np.load(tmp_path / "out" / "train.npz")
    ids = z["ids"].tolist()
    for s in STITCHES:
        k = ids.index(f"lowmotion-stitched/{s.name}/stitch/0000")
        head = z["joints"][z["offsets"][k]: z["offsets"][k + 1], 15, 1]
        assert head[0] > 1.5 and head.min() < 0.5 and head[-1] > 1.5, s.name
    assert m["splits"]["train"]["clips"] == 2 * m["totals"]["windows_before_mirroring"]
