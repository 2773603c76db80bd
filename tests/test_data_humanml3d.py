"""A HumanML3D folder as a data source: the layout we write, MotionDataset / stats / training / tasks on it.

The folder is written by our own code (tests/hml_fixture.py, mic_sim.data.humanml3d.write_humanml3d)
from our clips; nothing here is HumanML3D data."""

from __future__ import annotations

import numpy as np
import pytest

from mic_sim.data import MotionDataset
from mic_sim.data.humanml3d import (
    caption_tokens_table,
    export_dataset,
    is_humanml3d_dir,
    load_humanml3d_stats,
    read_split,
    read_texts,
    write_humanml3d,
)
from mic_sim.errors import UserError
from mic_sim.motion.features import decode
from mic_sim.motion.stats import FeatureStats


def test_written_layout_is_humanml3d(hml):
    assert is_humanml3d_dir(hml)
    for name in ("Mean.npy", "Std.npy", "train.txt", "val.txt", "test.txt", "train_val.txt", "all.txt"):
        assert (hml / name).is_file(), name
    mean, std = np.load(hml / "Mean.npy"), np.load(hml / "Std.npy")
    assert mean.shape == std.shape == (263,) and mean.dtype == std.dtype == np.float32
    # Std is constant inside each feature group (HumanML3D's cal_mean_variance)
    assert np.ptp(std[4:67]) == 0 and np.ptp(std[259:263]) == 0
    names = (hml / "all.txt").read_text().split()
    assert len(names) == len(set(names)) and any(n.startswith("M") for n in names)
    for name in names[:5]:
        vec = np.load(hml / "new_joint_vecs" / f"{name}.npy")
        joints = np.load(hml / "new_joints" / f"{name}.npy")
        assert vec.dtype == np.float32 and vec.shape[1] == 263
        assert joints.shape == (len(vec), 22, 3)  # new_joints = recover_from_ric(vecs): one frame per row
        np.testing.assert_allclose(joints, decode(vec.astype(np.float64)), atol=1e-5)
    line = (hml / "texts" / "000000.txt").read_text().splitlines()[0]
    caption, tokens, start, end = line.split("#")
    assert caption == "a person walks forward." and tokens.split()[2] == "walk/VERB"
    assert (float(start), float(end)) == (0.0, 0.0)
    timed = read_texts(hml / "texts" / "000000.txt")[-1]
    assert timed[2:] == (1.0, 4.0)


def test_motion_dataset_reads_the_folder_as_mdm_does(hml):
    ds = MotionDataset(hml, "train")
    assert ds.layout == "humanml3d" and len(ds) == len(ds.ids) == len(ds.lengths)
    whole, sub = ds["000000"], ds["000000@20-80"]  # the timed caption 1.0-4.0 s: frames 20..80
    vec = np.load(hml / "new_joint_vecs" / "000000.npy")
    np.testing.assert_array_equal(whole.features, vec)
    np.testing.assert_array_equal(sub.features, vec[20:80])
    np.testing.assert_array_equal(sub.joints, np.load(hml / "new_joints" / "000000.npy")[20:80])
    assert sub.captions == ["a person takes a few steps."]
    assert "a person takes a few steps." not in whole.captions
    assert whole.tokens[0] == ["a/DET", "person/NOUN", "walk/VERB", "forward/ADV"]
    assert ds["M000000"].mirrored and ds["M000000"].take == "000000" and not whole.mirrored
    assert whole.source == "humanml3d"
    for k in range(len(ds)):  # joints and features line up clip by clip
        assert ds[k].joints.shape[0] == ds[k].features.shape[0] == ds.lengths[k]
    test = MotionDataset(hml, "test")
    assert test.summary["skipped"]["length"] == 1  # the 29-frame clip: MDM keeps 40 <= frames < 200
    assert all(40 <= n < 200 for n in test.lengths)
    only_timed = [i for i in test.ids if "@" in i]
    assert len(only_timed) == 1 and only_timed[0].endswith("@10-90")
    padded, lengths = test.padded_features(196)
    assert padded.shape == (len(test), 196, 263) and (lengths == test.lengths).all()
    # the filter bounds are arguments
    assert len(MotionDataset(hml, "test", min_frames=20)) == len(test) + 1


def test_missing_files_are_skipped_and_counted(tmp_path):
    clip = {"name": "000001", "features": np.zeros((50, 263), np.float32), "texts": ["a person stands."]}
    root = write_humanml3d(tmp_path / "h", {"train": [clip], "val": [], "test": [dict(clip, name="000002")]},
                           stats=FeatureStats(np.zeros(263), np.ones(263)))
    with open(root / "test.txt", "a") as f:
        f.write("009999\n")
    entries, summary = read_split(root, "test")
    assert [e.id for e in entries] == ["000002"] and summary["skipped"]["missing_files"] == 1
    with pytest.raises(FileNotFoundError):
        MotionDataset(tmp_path, "train")  # neither layout


def test_stats_loader_reads_mean_std_where_stats_npz_is_asked_for(hml):
    st = FeatureStats.load(hml / "stats.npz")  # what the trainer asks for
    np.testing.assert_array_equal(st.mean, np.load(hml / "Mean.npy"))
    np.testing.assert_array_equal(st.std, np.load(hml / "Std.npy"))
    np.testing.assert_array_equal(FeatureStats.load(hml).std, st.std)
    np.testing.assert_array_equal(load_humanml3d_stats(hml).mean, st.mean)
    with pytest.raises(UserError, match="Mean.npy"):
        load_humanml3d_stats(hml / "texts")


def test_prior_training_reads_the_folder_unchanged(hml, tmp_path):
    from mic_sim.cli import main
    from mic_sim.prior.text import HashTextEncoder
    from mic_sim.prior.train import TrainData

    data = TrainData.from_dir(hml, "train", HashTextEncoder(16))
    ds = MotionDataset(hml, "train")
    assert len(data) == len(ds) and data.dropped == 0
    st = FeatureStats.load(hml / "stats.npz")
    np.testing.assert_allclose(data.clips[0], (ds[0].features - st.mean) / st.std, rtol=1e-6)
    out = tmp_path / "run"
    rc = main(["prior", "train", "--data", str(hml), "--out", str(out), "--steps", "1", "--batch", "4",
               "--latent-dim", "16", "--layers", "1", "--heads", "2", "--ff-size", "32", "--text-encoder",
               "hash-16", "--ckpt-every", "1", "--threads", "1", "--no-progress", "--eval-every", "0"])
    assert rc == 0 and (out / "prior.pt").is_file()
    import csv

    with open(out / "loss.csv", newline="") as f:
        last = list(csv.DictReader(f))[-1]
    assert float(last["val_loss"]) > 0  # validated on the folder's val split (val.txt; there is no val.npz)


def test_hsi1_known_scenario_from_the_folder(hml):
    from mic_sim.bench.tasks import HEAD, freeze_task_data, get_task

    data = freeze_task_data(hml, n_hsi1=16)
    test = MotionDataset(hml, "test")
    assert data["test_clips"] == len(test)
    for row in data["hsi1"]:
        clip = test[row["id"]]
        L = row["length"]
        assert L == min(clip.length, 196) and row["caption"] in clip.captions
        head = np.load(hml / "new_joints" / f"{clip.id.split('@')[0]}.npy")[:, HEAD, 1]
        a = int(clip.id.split("@")[1].split("-")[0]) if "@" in clip.id else 0
        np.testing.assert_allclose(row["targets"], head[a + np.array([0, L // 2, L - 1])], atol=1e-5)
    samples = get_task("hsi1", data=data).samples(4, seed=0)
    assert [s.prompt for s in samples] == [r["caption"] for r in data["hsi1"][:4]]
    assert len(data["open_set"]) >= 32


def test_caption_tokens_table(hml):
    table = caption_tokens_table(hml)
    assert table["a person walks forward."] == ["a/DET", "person/NOUN", "walk/VERB", "forward/ADV"]


def test_export_of_a_prepared_dataset(tmp_path):
    """Our own layout (a tiny hand-made DATA_DIR) -> the HumanML3D layout -> the same clips back."""
    import json

    from mic_sim.motion.features import encode
    from mic_sim.motion.synthetic import synthetic_motion

    rng = np.random.default_rng(0)
    data = tmp_path / "data"
    data.mkdir()
    caps = []
    for split in ("train", "val", "test"):
        joints = [synthetic_motion(50 + 5 * k, rng) for k in range(2)]
        feats = [encode(j) for j in joints]
        ids = [f"{split}/{k}" for k in range(2)]
        np.savez(data / f"{split}.npz", joints=np.concatenate(joints).astype(np.float32),
                 features=np.concatenate(feats), offsets=np.cumsum([0] + [len(j) for j in joints]),
                 feat_offsets=np.cumsum([0] + [len(f) for f in feats]), ids=np.array(ids),
                 mirrored=np.zeros(2, bool), sources=np.array(["syn"] * 2), takes=np.array(ids))
        caps += [{"id": i, "split": split, "captions": [f"a person walks {k}."]} for k, i in enumerate(ids)]
    (data / "captions.jsonl").write_text("".join(json.dumps(c) + "\n" for c in caps))
    FeatureStats.from_features([np.asarray(f) for f in feats]).save(data / "stats.npz")
    out = export_dataset(data, tmp_path / "hml")
    ours, theirs = MotionDataset(data, "test"), MotionDataset(out, "test")
    assert len(theirs) == 2 and theirs[1].captions == ours[1].captions
    np.testing.assert_array_equal(theirs[1].features, ours[1].features)
    np.testing.assert_array_equal(FeatureStats.load(out).std, FeatureStats.load(data / "stats.npz").std)
