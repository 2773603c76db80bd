"""The official T2M evaluator's loader and embeddings, on random weights of the official shapes saved in
the official key layout (text_mot_match/model/finest.tar, glove/our_vab_*, dataset/t2m_mean.npy), with
a HumanML3D-layout fixture written by our own code."""

from __future__ import annotations

import json
import math
import os
import pickle

import numpy as np
import pytest
import torch

from mic_sim.data import MotionDataset
from mic_sim.errors import UserError
from mic_sim.metrics.evaluator import evaluator_description, load_evaluator
from mic_sim.metrics.t2m_evaluator import (
    POS_ENUMERATOR,
    T2MEvaluator,
    WordVectorizer,
    build_t2m_networks,
    load_t2m_evaluator,
    official_state_shapes,
)

WORDS = ["unk", "sos", "eos", "a", "person", "walk", "forward", "someone", "slowly", "man", "in", "curve",
         "is", "ahead", "left", "right", "hand", "wave", "the", "raise", "both", "over", "head", "figure",
         "lift"]


def test_official_shapes_and_parameter_counts():
    shapes = official_state_shapes()
    counts = {k: sum(math.prod(s) for s in v.values()) for k, v in shapes.items()}
    # spec §3.1: 1,842,688 / 4,100,288 / 15,747,584 parameters
    assert counts == {"movement_encoder": 1_842_688, "text_encoder": 4_100_288, "motion_encoder": 15_747_584}
    assert shapes["movement_encoder"]["main.0.weight"] == (512, 259, 4)
    assert shapes["movement_encoder"]["main.3.weight"] == (512, 512, 4)
    assert shapes["text_encoder"]["pos_emb.weight"] == (300, 15)
    assert shapes["text_encoder"]["hidden"] == (2, 1, 512)
    assert shapes["motion_encoder"]["hidden"] == (2, 1, 1024)
    assert shapes["motion_encoder"]["output_net.0.weight"] == (1024, 2048)



@pytest.fixture(scope="module")
def t2m_root(tmp_path_factory, hml):
    """An MDM checkout's evaluator files: t2m/text_mot_match/model/finest.tar, glove/, dataset/."""
    root = tmp_path_factory.mktemp("mdm")
    torch.manual_seed(0)
    mov, txt, mot = build_t2m_networks()
    ck = root / "t2m" / "text_mot_match" / "model" / "finest.tar"
    ck.parent.mkdir(parents=True)
    opt = {"state": {}, "param_groups": [{"lr": 1e-4, "betas": (0.9, 0.999), "params": [0, 1]}]}
    torch.save({"movement_encoder": mov.state_dict(), "text_encoder": txt.state_dict(),
                "motion_encoder": mot.state_dict(), "opt_text_encoder": opt, "opt_motion_encoder": opt,
                "epoch": 41, "iter": 12345}, ck)
    glove = root / "glove"
    glove.mkdir()
    rng = np.random.default_rng(0)
    np.save(glove / "our_vab_data.npy", rng.standard_normal((len(WORDS), 300)).astype(np.float32))
    with open(glove / "our_vab_words.pkl", "wb") as f:
        pickle.dump(list(WORDS), f)
    with open(glove / "our_vab_idx.pkl", "wb") as f:
        pickle.dump({w: np.int64(i) for i, w in enumerate(WORDS)}, f)  # numpy ints: allowed
    (root / "dataset").mkdir()
    mean = np.load(hml / "Mean.npy").astype(np.float64) + 0.01
    std = np.load(hml / "Std.npy").astype(np.float64)
    std[:4] /= 25.0  # the evaluator's root / foot std differ from HumanML3D's by ~25x (spec §1.6)
    np.save(root / "dataset" / "t2m_mean.npy", mean)
    np.save(root / "dataset" / "t2m_std.npy", std)
    return {"root": root, "nets": (mov, txt, mot), "mean": mean, "std": std}


def _official_co_embeddings(ev, raw, m_lens, tokens):
    """MDM's get_co_embeddings restated: sort motions by length (descending), movement encoder on the
    normalised, zero-padded features without the foot contacts, pack m_lens // 4 sorted; the text
    batch is sorted by sent_len (T2M's collate) and packed sorted too."""
    x = (raw - ev.mean) / ev.std
    x[np.arange(raw.shape[1])[None] >= m_lens[:, None]] = 0
    x = torch.from_numpy(x.astype(np.float32))
    order = np.argsort(-m_lens, kind="stable")
    mov = ev.movement_encoder(x[order][..., :-4])
    me = ev.motion_encoder
    packed = torch.nn.utils.rnn.pack_padded_sequence(
        me.input_emb(mov), torch.as_tensor(m_lens[order] // 4), batch_first=True)
    _, last = me.gru(packed, me.hidden.repeat(1, len(order), 1))
    motion = me.output_net(torch.cat([last[0], last[1]], -1))
    enc = [ev.words.encode_tokens(t) for t in tokens]
    sl = np.array([e[2] for e in enc])
    t_order = np.argsort(-sl, kind="stable")
    we = torch.from_numpy(np.stack([enc[i][0] for i in t_order]))
    po = torch.from_numpy(np.stack([enc[i][1] for i in t_order]))
    te = ev.text_encoder
    packed = torch.nn.utils.rnn.pack_padded_sequence(
        te.input_emb(we + te.pos_emb(po)), torch.as_tensor(sl[t_order]), batch_first=True)
    _, last = te.gru(packed, te.hidden.repeat(1, len(t_order), 1))
    text = te.output_net(torch.cat([last[0], last[1]], -1))
    unsort_m, unsort_t = np.argsort(order), np.argsort(t_order)
    return text.detach().numpy()[unsort_t], motion.detach().numpy()[unsort_m]


def test_loader_reads_the_official_layout_and_embeds_as_mdm_does(t2m_root, hml):
    ev = load_evaluator(f"t2m:{t2m_root['root']},data={hml}")
    assert isinstance(ev, T2MEvaluator) and ev.kind == "t2m" and ev.meta["epoch"] == 41
    mov, txt, mot = t2m_root["nets"]
    for net, ours in ((mov, ev.movement_encoder), (txt, ev.text_encoder), (mot, ev.motion_encoder)):
        for k, v in net.state_dict().items():
            torch.testing.assert_close(ours.state_dict()[k], v)
    np.testing.assert_allclose(ev.mean, t2m_root["mean"].astype(np.float32))
    ds = MotionDataset(hml, "test")
    feats, lens = ds.padded_features(196)
    feats, lens = feats[:12], lens[:12] // 4 * 4
    tokens = [ds.tokens[k][0] for k in range(12)]
    got_m = ev.embed_motion(feats, lens)
    got_t = ev.embed_tokens(tokens)
    want_t, want_m = _official_co_embeddings(ev, feats, lens, tokens)
    np.testing.assert_allclose(got_m, want_m, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(got_t, want_t, rtol=1e-4, atol=1e-5)
    # embed_text finds a dataset caption's own tokens
    ev.token_sources.clear()
    np.testing.assert_allclose(ev.embed_text([ds.captions[0][0]]), got_t[:1], rtol=1e-5, atol=1e-6)
    assert ev.token_sources == {"humanml3d": 1}
    ev.embed_text(["a man walks slowly ahead and waves"])  # not a dataset caption
    assert sum(ev.token_sources.values()) == 2
    assert "T2M evaluator" in evaluator_description(ev) and "humanml3d 1" in evaluator_description(ev)
    # FID of the real test split against its own reference statistics is 0 (up to sqrtm's error on
    # a rank-deficient covariance: 44 clips in 512 dimensions)
    assert abs(ev.fid_to_reference(ev.embed_dataset(hml, "test"))) < 1e-3
    joints = np.stack([ds[k].joints[:60] for k in range(3)])
    assert ev.embed_joints(joints, np.array([60, 50, 41])).shape == (3, 512)


def test_word_vectorizer_follows_t2m(t2m_root):
    wv = WordVectorizer.load(t2m_root["root"] / "glove")
    we, po, n = wv.encode_tokens(["a/DET", "person/NOUN", "walk/VERB", "left/ADJ", "zebra/NOUN"])
    assert n == 7 and we.shape == (22, 300) and po.shape == (22, 15)
    np.testing.assert_array_equal(we[0], wv.word2vec["sos"])
    np.testing.assert_array_equal(we[6], wv.word2vec["eos"])
    np.testing.assert_array_equal(we[7:], np.broadcast_to(wv.word2vec["unk"], (15, 300)))
    assert po[1].argmax() == POS_ENUMERATOR["DET"] and po[2].argmax() == POS_ENUMERATOR["NOUN"]
    assert po[3].argmax() == POS_ENUMERATOR["Act_VIP"]  # "walk" is in the VIP list: it overrides VERB
    assert po[4].argmax() == POS_ENUMERATOR["Loc_VIP"]
    np.testing.assert_array_equal(we[5], wv.word2vec["unk"])  # no vector: unk, OTHER
    assert po[5].argmax() == POS_ENUMERATOR["OTHER"] and po[0].argmax() == POS_ENUMERATOR["OTHER"]
    _, _, n = wv.encode_tokens(["walk/VERB"] * 25)
    assert n == 22  # sos + 20 + eos


def test_reference_row_and_cli_on_a_humanml3d_folder(t2m_root, hml, tmp_path, monkeypatch):
    from mic_sim.cli import main

    out = tmp_path / "ref.json"
    rc = main(["evaluator", "eval", "--data", str(hml), "--evaluator", f"t2m:{t2m_root['root']}",
               "--json", str(out)])
    assert rc == 0
    row = json.loads(out.read_text())
    assert row["evaluator"].startswith("T2M evaluator")
    assert row["test_clips"] == len(MotionDataset(hml, "test"))
    for key in ("r_precision_top3", "matching_score", "fid_test_vs_train", "diversity_test"):
        assert np.isfinite(row[key]), key
    # the bench's cells call load_evaluator() with no argument: $MIC_SIM_EVALUATOR selects T2M there
    monkeypatch.setenv("MIC_SIM_EVALUATOR", f"t2m:{t2m_root['root']},data={hml}")
    assert load_evaluator().kind == "t2m"


def test_missing_or_unsafe_files_are_user_errors(t2m_root, tmp_path):
    with pytest.raises(UserError, match="finest.tar.*our_vab_data.npy.*mean.npy"):
        load_t2m_evaluator(f"t2m:{tmp_path}")
    bad = tmp_path / "glove"
    bad.mkdir()
    np.save(bad / "our_vab_data.npy", np.zeros((1, 300), np.float32))
    with open(bad / "our_vab_words.pkl", "wb") as f:
        pickle.dump(["unk"], f)
    with open(bad / "our_vab_idx.pkl", "wb") as f:
        pickle.dump({"unk": os.system}, f)  # a function reference: not vocabulary data
    with pytest.raises(UserError, match="refusing"):
        WordVectorizer.load(bad)
