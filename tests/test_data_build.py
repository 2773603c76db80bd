"""End-to-end `mic-sim data prepare` on the raw fixtures (folder and .tar.xz), manifest, MotionDataset."""

import json
import shutil
import tarfile
from pathlib import Path

import numpy as np
import pytest

from mic_sim.cli import main as cli_main
from mic_sim.data.build import build_dataset
from mic_sim.data.dataset import MotionDataset
from mic_sim.data.sources import iter_archive, iter_folder
from mic_sim.motion.features import encode
from mic_sim.motion.stats import FeatureStats

RAW = Path(__file__).parent / "fixtures" / "raw"


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("data")
    rc = cli_main(["data", "prepare", "--mocap", str(RAW), "--out", str(out), "--workers", "1", "--quiet"])
    assert rc == 0
    return out


def test_layout_and_manifest(built):
    for name in ("manifest.json", "train.npz", "val.npz", "test.npz", "captions.jsonl", "stats.npz"):
        assert (built / name).is_file(), name
    m = json.loads((built / "manifest.json").read_text())
    reasons = {Path(s["file"]).name: s["reason"] for s in m["skipped"]}
    # the corrupt file and the too-short clip are skipped with their reasons; the build did not abort
    assert "dataset-2_run_normal_999.bvh" in reasons and "BVHError" in reasons["dataset-2_run_normal_999.bvh"]
    assert "too short" in reasons["07_01.bvh"]
    assert m["totals"]["source_files_used"] == 2  # the Bandai walk and the HDM05 clip
    assert m["totals"]["clips_after_mirroring"] == 2 * m["totals"]["windows_before_mirroring"] == 4
    assert m["totals"]["minutes_after_mirroring"] == pytest.approx(
        2 * m["totals"]["minutes_before_mirroring"], abs=0.011)
    assert set(m["sources"]) >= {"bandai", "hdm05"}
    assert m["sources"]["cmu"]["skipped"] == 1


def test_dataset_loader_and_splits(built):
    clips = []
    takes_per_split = {}
    for split in ("train", "val", "test"):
        ds = MotionDataset(built, split)
        takes_per_split[split] = set(ds.takes)
        assert len(ds.lengths) == len(ds)
        for c in ds:
            clips.append(c)
            assert c.joints.shape[0] == c.features.shape[0] + 1 and c.joints.shape[1:] == (22, 3)
            assert c.features.shape[1] == 263 and c.features.dtype == np.float32
            assert c.captions and all(isinstance(s, str) for s in c.captions)
            # stored features are the codec of the stored joints
            np.testing.assert_allclose(c.features, encode(c.joints.astype(np.float64), canonical=True),
                                       atol=1e-4)
    assert len(clips) == 4
    # no take in two splits
    all_takes = [t for s in takes_per_split.values() for t in s]
    assert len(all_takes) == len(set(all_takes))
    by_id = {c.id: c for c in clips}
    for c in clips:
        if c.mirrored:
            orig = by_id[c.id[:-1]]
            assert c.take == orig.take
            assert any(("left" in a) != ("left" in b) or ("right" in a) != ("right" in b)
                       for a, b in zip(c.captions, orig.captions)) or not any(
                "left" in a or "right" in a for a in orig.captions)
    train = MotionDataset(built, "train")
    assert len(train) > 0
    stats = FeatureStats.load(built / "stats.npz")
    np.testing.assert_allclose(stats.mean, train.features.mean(0), rtol=1e-4, atol=1e-5)
    padded, lengths = train.padded_features()
    assert padded.shape == (len(train), 196, 263) and (lengths == train.lengths).all()
    with pytest.raises(ValueError):
        MotionDataset(built, "dev")


def test_build_deterministic_and_from_archive(built, tmp_path):
    # the same raw files packed into a .tar.xz give identical data (and the pool path is exercised)
    mocap = tmp_path / "mocap"
    mocap.mkdir()
    with tarfile.open(mocap / "fixtures.tar.xz", "w:xz") as tar:
        for top in sorted(p for p in RAW.iterdir() if p.is_dir()):
            tar.add(top, arcname=top.name)
    names_tar = sorted(n for n, _ in iter_archive(mocap / "fixtures.tar.xz"))
    names_dir = sorted(n[len("x/"):] for n, _ in iter_folder(RAW, prefix="x/"))
    assert names_tar == names_dir
    out = tmp_path / "out"
    build_dataset(mocap, out, workers=2, progress=False)
    for split in ("train", "val", "test"):
        a, b = np.load(built / f"{split}.npz"), np.load(out / f"{split}.npz")
        assert list(a["ids"]) == list(b["ids"])
        np.testing.assert_array_equal(a["joints"], b["joints"])
    assert (built / "captions.jsonl").read_text() == (out / "captions.jsonl").read_text()


def test_limit_and_missing_folder(tmp_path):
    m = build_dataset(RAW, tmp_path / "lim", workers=1, limit=1, progress=False)
    assert all(v <= 1 for v in m["files_submitted"].values())
    with pytest.raises(FileNotFoundError):
        build_dataset(tmp_path / "nope", tmp_path / "o", workers=1, progress=False)


def test_unreadable_archive_is_skipped(tmp_path):
    mocap = tmp_path / "mocap"
    shutil.copytree(RAW / "bandai", mocap / "bandai")
    (mocap / "broken.tar.xz").write_bytes(b"not an archive at all")
    m = build_dataset(mocap, tmp_path / "out", workers=1, progress=False)
    assert any(s["file"] == "broken.tar.xz" for s in m["skipped"])
    assert m["totals"]["source_files_used"] == 1
