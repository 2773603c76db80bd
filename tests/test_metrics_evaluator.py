"""The text-motion evaluator: forward/masking, save/load, a tiny training run on synthetic data."""

import json

import numpy as np
import pytest
import torch

from mic_sim.metrics.evaluator import (
    TextMotionEvaluator,
    build_networks,
    generative_metrics,
    length_buckets,
    load_evaluator,
    train_evaluator,
)

WORDS = ("jumps", "walks", "sits", "waves")


class BagOfWords:
    """Deterministic stand-in for MiniLM: one-hot of the action word plus a little hash noise."""

    def encode(self, texts, batch_size=0):
        out = np.zeros((len(texts), 384), np.float32)
        for i, t in enumerate(texts):
            for k, w in enumerate(WORDS):
                out[i, k] = float(w in t)
            out[i, 10 + (hash(t) % 300)] += 0.1
        return out


def fake_split(root, split, n, rng):
    feats, ids, caps = [], [], []
    for k in range(n):
        cls = k % 4
        t = int(rng.integers(40, 90))
        f = rng.normal(0, 0.1, (t, 263)).astype(np.float32)
        f[:, 4 + cls * 10: 14 + cls * 10] += 1.0  # the class shows in a block of channels
        feats.append(f)
        ids.append(f"{split}/{k:03d}")
        caps.append({"id": ids[-1], "split": split,
                     "captions": [f"a person {WORDS[cls]}.", f"someone {WORDS[cls]}"]})
    joints = [np.zeros((len(f) + 1, 22, 3), np.float32) for f in feats]
    np.savez(root / f"{split}.npz", joints=np.concatenate(joints), features=np.concatenate(feats),
             offsets=np.cumsum([0] + [len(j) for j in joints]),
             feat_offsets=np.cumsum([0] + [len(f) for f in feats]), ids=np.array(ids),
             mirrored=np.zeros(n, bool), sources=np.array(["fake"] * n), takes=np.array(ids))
    return caps


@pytest.fixture(scope="module")
def fake_data(tmp_path_factory):
    root = tmp_path_factory.mktemp("evdata")
    rng = np.random.default_rng(0)
    splits = (("train", 96), ("val", 64), ("test", 32))
    caps = [c for split, n in splits for c in fake_split(root, split, n, rng)]
    (root / "captions.jsonl").write_text("".join(json.dumps(c) + "\n" for c in caps))
    np.savez(root / "stats.npz", mean=np.zeros(263, np.float32), std=np.ones(263, np.float32))
    return root


def test_networks_shapes_and_padding_invariance():
    torch.manual_seed(0)
    me, th = build_networks(hidden=16, dim=8)
    ev = TextMotionEvaluator(me, th, np.zeros(263), np.ones(263), {}, {})
    f = np.random.default_rng(0).normal(size=(3, 40, 263)).astype(np.float32)
    e = ev.embed_motion(f, [40, 20, 8])
    assert e.shape == (3, 8)
    np.testing.assert_allclose(np.linalg.norm(e, axis=1), 1.0, atol=1e-6)
    g = f.copy()
    g[1, 20:] = 99.0  # rows past the length do not matter
    np.testing.assert_allclose(ev.embed_motion(g, [40, 20, 8]), e, atol=1e-6)
    with pytest.raises(ValueError, match="lengths"):
        ev.embed_motion(f, [41, 20, 8])
    with pytest.raises(ValueError, match="263"):
        ev.embed_motion(f[..., :259])


def test_length_buckets_cover_and_group():
    rng = np.random.default_rng(0)
    lens = rng.integers(40, 197, 100)
    b = length_buckets(lens, 16, rng)
    assert len(b) == 6 and len(set(np.concatenate(b))) == 96
    assert np.mean([np.ptp(lens[x]) for x in b]) < 40  # similar lengths inside a batch


def test_tiny_training_learns_and_round_trips(fake_data, tmp_path):
    out = tmp_path / "ev.pt"
    ev = train_evaluator(fake_data, out=out, epochs=5, batch_size=16, lr=3e-3, hidden=16, dim=16,
                         sentence_encoder=BagOfWords(), log=lambda *a: None)
    h = ev.meta["history"]
    assert h[-1]["loss"] < h[0]["loss"]
    # 4 classes in 32-batches: perfect class retrieval gives top-3 R-precision of about 3/8; chance 3/32
    assert ev.meta["val_r3"] > 0.2
    loaded = load_evaluator(out)
    loaded.sentence_encoder = BagOfWords()
    ev.sentence_encoder = BagOfWords()
    f = np.random.default_rng(1).normal(size=(4, 48, 263)).astype(np.float32)
    np.testing.assert_allclose(loaded.embed_motion(f, [48, 40, 12, 4]), ev.embed_motion(f, [48, 40, 12, 4]),
                               atol=2e-2)  # stored in float16
    t = ["a person walks."]
    np.testing.assert_allclose(loaded.embed_text(t), ev.embed_text(t), atol=2e-2)
    assert out.stat().st_size < 2_000_000
    assert loaded.fid_to_reference(loaded.embed_motion(f, [48, 40, 12, 4]) @ np.eye(16)) > 0
    mu, cov = loaded.reference_stats["test"]
    assert mu.shape == (16,) and cov.shape == (16, 16)
    with pytest.raises(FileNotFoundError):
        load_evaluator(tmp_path / "missing.pt")


def test_generative_metrics_keys():
    rng = np.random.default_rng(0)
    m = rng.normal(size=(64, 8))
    r = generative_metrics(m, m + 0.001, rng.normal(size=(100, 8)), rng)
    assert r["r_precision_top1"] == 1.0 and r["matching_score"] == pytest.approx(0.001 * np.sqrt(8))
    assert set(r) == {"fid", "diversity", "r_precision_top1", "r_precision_top2", "r_precision_top3",
                      "matching_score"}


def test_real_data_reference_row_and_card(fake_data, tmp_path):
    from mic_sim.metrics.commands import model_card, real_data_reference

    ev = train_evaluator(fake_data, epochs=2, batch_size=16, hidden=16, dim=16, sentence_encoder=BagOfWords(),
                         log=lambda *a: None)
    ev.sentence_encoder = BagOfWords()
    ref = real_data_reference(fake_data, ev)
    assert ref["test_clips"] == 32 and ref["skating"] == 0.0 and ref["max_acc"] == 0.0
    assert 0 <= ref["r_precision_top3"] <= 1 and ref["fid_test_vs_train"] >= -1e-9
    assert "Real-data reference row" in model_card(ev, ref)
