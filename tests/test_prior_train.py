"""Training: stateless batches, exact resume, CLI train -> generate on a tiny synthetic dataset folder."""

import json

import numpy as np
import pytest
import torch

from mic_sim.prior.denoiser import DenoiserConfig
from mic_sim.prior.text import HashTextEncoder
from mic_sim.prior.train import TrainConfig, TrainData, Trainer

TINY = DenoiserConfig(latent_dim=16, layers=1, heads=2, ff_size=32, text_dim=8).to_dict()


@pytest.fixture(autouse=True)
def _one_thread(one_thread):
    """One torch thread for every test here (conftest.one_thread)."""


class _Stats:
    mean = np.zeros(263, np.float32)
    std = np.ones(263, np.float32)


def tiny_data(n=12, seed=0, min_len=8, max_len=24):
    rng = np.random.default_rng(seed)
    feats = [rng.normal(size=(int(rng.integers(5, 30)), 263)).astype(np.float32) for _ in range(n)]
    caps = [[f"a person does thing {k % 3}", f"someone moves {k}"] for k in range(n)]
    return TrainData(feats, caps, _Stats(), HashTextEncoder(8), min_len=min_len, max_len=max_len)


def test_batches_are_stateless_valid_and_bucketed():
    d = tiny_data()
    assert len(d) + d.dropped == 12 and all(len(c) >= 8 for c in d.clips)
    x0, lengths, emb = d.batch(0, 5, 4, bucket=3)
    x0b, lengths_b, emb_b = d.batch(0, 5, 4, bucket=3)
    torch.testing.assert_close(x0, x0b, rtol=0, atol=0)
    assert x0.shape[1] == lengths.max() and emb.shape == (4, 8)
    assert ((lengths >= 8) & (lengths <= 24)).all()
    for r in range(4):
        assert (x0[r, lengths[r] :] == 0).all() and (x0[r, : lengths[r]].abs().sum(-1) > 0).all()
    # every crop is a contiguous window of some clip
    for r in range(4):
        win = x0[r, : lengths[r]].numpy()
        assert any(
            np.allclose(c[s : s + len(win)], win) for c in d.clips for s in range(len(c) - len(win) + 1)
        )
    # the bucket batches of one chunk are sorted groups: their length ranges do not interleave
    spans = sorted((int(b[1].min()), int(b[1].max())) for b in (d.batch(0, k, 4, bucket=3) for k in range(3)))
    assert all(spans[i][1] <= spans[i + 1][0] for i in range(2))


def _state(tr):
    return {k: v.clone() for k, v in tr.model.state_dict().items()}, {
        k: v.clone() for k, v in tr.ema.state_dict().items()
    }


def test_resume_is_bit_identical(tmp_path):
    cfg = TrainConfig(
        steps=6,
        batch=4,
        ckpt_every=3,
        bucket=2,
        warmup=2,
        model=dict(TINY),
        val_batches=1,
        text_encoder="hash-8",
    )
    d, v = tiny_data(), tiny_data(seed=1)
    full = Trainer(cfg, d, tmp_path / "full", v)
    full.run(progress=False)
    part = Trainer(cfg, d, tmp_path / "part", v)
    part.run(max_steps=3, progress=False)
    assert (tmp_path / "part" / "last.pt").exists() and part.step == 3
    resumed = Trainer(cfg, d, tmp_path / "part", v)
    resumed.load()
    assert resumed.step == 3
    resumed.run(progress=False)
    (m1, e1), (m2, e2) = _state(full), _state(resumed)
    for k in m1:
        torch.testing.assert_close(m1[k], m2[k], rtol=0, atol=0)
        torch.testing.assert_close(e1[k], e2[k], rtol=0, atol=0)
    assert [r["loss"] for r in full.rows] == [r["loss"] for r in resumed.rows]
    # a different seed trains differently
    other = Trainer(TrainConfig(**{**cfg.__dict__, "seed": 1}), d, tmp_path / "other", v)
    other.run(progress=False)
    assert not torch.equal(other.model.state_dict()["embed_text.weight"], m1["embed_text.weight"])
    for name in ["loss.csv", "loss.png", "prior.pt"]:
        assert (tmp_path / "full" / name).exists()


def test_init_from_an_exported_prior_seeds_model_and_ema(tmp_path):
    """A new machine has only the shipped prior (fp16 EMA weights), not the run's last.pt: init_from
    takes it, both the model and the EMA start at its weights, and another model config is refused."""
    cfg = TrainConfig(steps=2, batch=4, ckpt_every=100, bucket=2, warmup=1, model=dict(TINY),
                      text_encoder="hash-8")
    src = Trainer(cfg, tiny_data(), tmp_path / "src", None)
    src.run(progress=False)
    exported = src.prior().state(half=True)["state_dict"]
    warm = Trainer(TrainConfig(**{**cfg.__dict__, "seed": 3}), tiny_data(), tmp_path / "warm", None)
    assert not torch.equal(warm.ema.state_dict()["embed_text.weight"], exported["embed_text.weight"].float())
    warm.init_from(tmp_path / "src" / "prior.pt")
    for mod in (warm.model, warm.ema):
        for k, v in mod.state_dict().items():
            torch.testing.assert_close(v, exported[k].float(), rtol=0, atol=0)
    assert warm.info["init_from"]["step"] == 2 and warm.info["init_from"]["weights"].startswith("exported")
    warm.run(progress=False)  # trains on from there
    resumed = Trainer(TrainConfig(**{**cfg.__dict__, "seed": 3}), tiny_data(), tmp_path / "warm", None)
    resumed.load()  # a resumed run keeps where its warm start came from
    assert resumed.info["init_from"] == warm.info["init_from"]
    assert resumed.prior().info["init_from"]["path"] == "prior.pt"
    wider = TrainConfig(**{**cfg.__dict__, "model": {**TINY, "latent_dim": 32}})
    with pytest.raises(ValueError, match="another model config"):
        Trainer(wider, tiny_data(), tmp_path / "wide", None).init_from(tmp_path / "src" / "prior.pt")
    torch.save({"junk": 1}, tmp_path / "junk.pt")
    with pytest.raises(ValueError, match="neither"):
        warm.init_from(tmp_path / "junk.pt")


def test_loss_decreases_on_a_tiny_problem(tmp_path):
    """Overfit 2 clips: the masked x0 loss must fall well below its initial value."""
    rng = np.random.default_rng(0)
    base = np.sin(np.linspace(0, 6, 16))[:, None] * rng.normal(size=(1, 263))
    feats = [base.astype(np.float32), (-base).astype(np.float32)]
    d = TrainData(feats, [["up"], ["down"]], _Stats(), HashTextEncoder(8), min_len=16, max_len=16)
    cfg = TrainConfig(
        steps=80,
        text_encoder="hash-8",
        batch=8,
        ckpt_every=1000,
        bucket=1,
        warmup=10,
        lr=5e-3,
        model=dict(TINY),
        full_clip_prob=1.0,
    )
    tr = Trainer(cfg, d, tmp_path / "t", None)
    tr.run(progress=False)
    first, last = np.mean([r["loss"] for r in tr.rows[:10]]), np.mean([r["loss"] for r in tr.rows[-20:]])
    assert last < 0.5 * first, (first, last)


def _write_dataset(root, rng):
    from mic_sim.motion.features import encode
    from mic_sim.motion.stats import FeatureStats
    from mic_sim.motion.synthetic import synthetic_motion

    root.mkdir()
    lines, allf = [], []
    for split, n in [("train", 6), ("val", 2), ("test", 2)]:
        joints, feats, ids = [], [], []
        for k in range(n):
            j = synthetic_motion(int(rng.integers(45, 60)), rng).astype(np.float32)
            joints.append(j)
            feats.append(encode(j).astype(np.float32))
            ids.append(f"{split}{k}")
            lines.append(
                {
                    "id": ids[-1],
                    "split": split,
                    "source": "synthetic",
                    "take": ids[-1],
                    "mirrored": False,
                    "length": len(feats[-1]),
                    "captions": [f"a person walks {k}", "someone walks"],
                }
            )
        allf += feats if split == "train" else []
        np.savez(
            root / f"{split}.npz",
            joints=np.concatenate(joints),
            features=np.concatenate(feats),
            offsets=np.cumsum([0] + [len(j) for j in joints]),
            feat_offsets=np.cumsum([0] + [len(f) for f in feats]),
            ids=np.array(ids),
            mirrored=np.zeros(n, bool),
            sources=np.array(["synthetic"] * n),
            takes=np.array(ids),
        )
    (root / "captions.jsonl").write_text("\n".join(json.dumps(x) for x in lines) + "\n")
    FeatureStats.from_features(allf).save(root / "stats.npz")


def test_cli_train_resume_and_generate(tmp_path):
    pytest.importorskip("mic_sim.data.dataset")
    from mic_sim.cli import main

    _write_dataset(tmp_path / "data", np.random.default_rng(0))
    base = [
        "prior",
        "train",
        "--data",
        str(tmp_path / "data"),
        "--out",
        str(tmp_path / "ck"),
        "--batch",
        "4",
        "--latent-dim",
        "16",
        "--layers",
        "1",
        "--heads",
        "2",
        "--ff-size",
        "32",
        "--text-encoder",
        "hash-8",
        "--ckpt-every",
        "2",
        "--threads",
        "1",
        "--no-progress",
    ]
    assert main(base + ["--steps", "4"]) == 0
    assert main(base + ["--steps", "4"]) == 2  # refuses to overwrite without --resume
    assert main(base + ["--steps", "6", "--resume"]) == 0
    ck = torch.load(tmp_path / "ck" / "last.pt", weights_only=True)
    assert ck["step"] == 6
    out = tmp_path / "gen"
    assert (
        main(
            [
                "generate",
                "--prompt",
                "a person walks",
                "--n",
                "2",
                "--out",
                str(out),
                "--length",
                "30",
                "--steps",
                "5",
                "--prior",
                str(tmp_path / "ck" / "prior.pt"),
                "--threads",
                "1",
            ]
        )
        == 0
    )
    joints = np.load(out / "joints.npy")
    res = np.load(out / "results.npy", allow_pickle=True).item()
    assert joints.shape == (2, 30, 22, 3) and np.isfinite(joints).all()
    assert np.load(out / "features.npy").shape == (2, 30, 263)
    assert res["motion"].shape == (2, 22, 3, 30) and res["num_samples"] == 1 and res["num_repetitions"] == 2
    assert res["text"] == ["a person walks"] * 2 and list(res["lengths"]) == [30, 30]
    assert (out / "sample00_rep01.png").exists()

    # the geometric losses through the CLI, and the held-out evaluation with its simulation check
    geo = [a if a != str(tmp_path / "ck") else str(tmp_path / "geo") for a in base]
    assert main(geo + ["--steps", "2", "--foot-contact-weight", "1", "--velocity-weight", "0.5"]) == 0
    saved = json.loads((tmp_path / "geo" / "train_config.json").read_text())["train_config"]
    assert saved["foot_contact_weight"] == 1.0 and saved["velocity_weight"] == 0.5
    from mic_sim.prior.evaluate import evaluate
    from mic_sim.prior.model import load_prior

    ev = evaluate(load_prior(tmp_path / "geo" / "prior.pt"), tmp_path / "data", n=2, steps=2,
                  text_samples=1, speed_check=False, out_dir=tmp_path / "ev")
    report = (tmp_path / "ev" / "README.md").read_text()
    assert "simulation check pass rate" in report and f"{ev['skating_ratio_vs_real']:.2f}x" in report
    for who in ("real", "generated"):
        sim = ev["simulation"][who]
        assert 0.0 <= sim["pass_rate"] <= 1.0 and sum(sim["reasons"].values()) == 2
    assert np.isfinite(ev["skating_ratio_vs_real"])


# -- source weights, loss weights per feature group, the gait curve -------------------------------

def test_source_weights_set_the_draw_probabilities():
    rng = np.random.default_rng(0)
    feats = [rng.normal(size=(30, 263)).astype(np.float32) for _ in range(10)]
    caps = [["a person walks"]] * 10
    sources = ["bandai"] * 9 + ["lowmotion"]
    d = TrainData(feats, caps, _Stats(), HashTextEncoder(8), 8, 24, sources)
    assert d.source_shares() == pytest.approx({"bandai": 0.9, "lowmotion": 0.1})
    d.set_source_weights({"lowmotion": 9.0})
    assert d.source_shares() == pytest.approx({"bandai": 0.5, "lowmotion": 0.5})
    # the drawn crops follow them: clip 9's rows are the only ones equal to feats[9] windows
    low = (feats[9] - 0.0) / 1.0
    hits = total = 0
    for step in range(40):
        x0, lengths, _ = d.batch(0, step, 8, bucket=1)
        for r in range(8):
            win = x0[r, : lengths[r]].numpy()
            total += 1
            hits += any(np.allclose(low[s : s + len(win)], win) for s in range(len(low) - len(win) + 1))
    assert 0.38 < hits / total < 0.62
    with pytest.raises(ValueError, match=">= 0"):
        d.set_source_weights({"bandai": -1})
    with pytest.raises(ValueError, match="sources"):
        TrainData(feats, caps, _Stats(), HashTextEncoder(8), 8, 24, sources[:3])


def test_channel_weights_equal_weights_give_mdm_loss_and_groups_are_placed():
    from mic_sim.prior.diffusion import GaussianDiffusion
    from mic_sim.prior.train import channel_weights

    w = channel_weights({"root": 10.0, "rot6d": 0.5, "lin_vel": 3.0})
    assert w[0] == 10 and w[3] == 10 and w[1] == 3 and w[2] == 3  # a named part wins over "root"
    assert (w[67:193] == 0.5).all() and (w[4:67] == 1).all() and (w[193:] == 1).all()
    with pytest.raises(ValueError, match="unknown feature groups"):
        channel_weights({"roots": 1.0})
    diff = GaussianDiffusion()
    g = torch.Generator().manual_seed(0)
    x0 = torch.randn(3, 10, 263, generator=g)
    noise = torch.randn(3, 10, 263, generator=g)
    t = torch.tensor([3, 300, 900])
    lens = torch.tensor([10, 7, 4])

    def model(xt, tt):
        return 0.5 * xt

    plain = diff.training_loss(model, x0, lens, t, noise)
    ones = diff.training_loss(model, x0, lens, t, noise, channel_weights=torch.full((263,), 4.0))
    torch.testing.assert_close(plain, ones)
    only_root = diff.training_loss(model, x0, lens, t, noise, channel_weights=(torch.arange(263) < 4).float())
    xt = diff.q_sample(x0, t, noise)
    mask = (torch.arange(10)[None] < lens[:, None]).float()
    manual = (((0.5 * xt - x0)[..., :4] ** 2).sum(-1) * mask).sum(-1) / (mask.sum(-1) * 4)
    torch.testing.assert_close(only_root, manual)


def test_evaluator_curve_is_recorded_saved_and_resumed(tmp_path):
    calls = []

    def evaluator(prior):
        calls.append(prior.info["steps"])
        with torch.no_grad():
            x = prior.sample(["a person does thing 0"], 6, [0], steps=2)
        return {"ddim2": {"walk": {"mean_abs": float(x.abs().mean())}}}

    cfg = TrainConfig(steps=6, batch=4, ckpt_every=100, bucket=2, warmup=2, model=dict(TINY),
                      val_batches=0, text_encoder="hash-8", eval_every=2)
    tr = Trainer(cfg, tiny_data(), tmp_path / "run", evaluator=evaluator)
    tr.run(max_steps=4, progress=False)
    assert calls == [2, 4] and [c["step"] for c in tr.curve] == [2, 4]
    saved = json.loads((tmp_path / "run" / "gait_curve.json").read_text())
    assert [c["step"] for c in saved] == [2, 4] and "result" in saved[0]
    again = Trainer(cfg, tiny_data(), tmp_path / "run", evaluator=evaluator)
    again.load()
    again.run(progress=False)
    assert [c["step"] for c in again.curve] == [2, 4, 6]
    # evaluation does not perturb training: the same run without an evaluator ends in the same weights
    plain = Trainer(TrainConfig(**{**cfg.__dict__, "eval_every": 0}), tiny_data(), tmp_path / "plain")
    plain.run(progress=False)
    for k, v in plain.model.state_dict().items():
        torch.testing.assert_close(v, again.model.state_dict()[k], rtol=0, atol=0)


def test_emphasised_stats_divide_the_named_groups_std():
    from mic_sim.motion.stats import FeatureStats
    from mic_sim.prior.train import emphasised_stats

    base = FeatureStats(np.linspace(-1, 1, 263), np.linspace(0.5, 2.0, 263))
    e = emphasised_stats(base, {"root": 3.0, "ric": 2.0, "lin_vel": 5.0})
    np.testing.assert_allclose(e.std[[0, 3]], base.std[[0, 3]] / 3, rtol=1e-6)
    np.testing.assert_allclose(e.std[1:3], base.std[1:3] / 5, rtol=1e-6)  # named part wins over "root"
    np.testing.assert_allclose(e.std[4:67], base.std[4:67] / 2, rtol=1e-6)
    np.testing.assert_array_equal(e.std[67:], base.std[67:])
    np.testing.assert_array_equal(e.mean, base.mean)
    assert emphasised_stats(base, {}) is base
    with pytest.raises(ValueError, match="unknown"):
        emphasised_stats(base, {"feet": 2.0})
    with pytest.raises(ValueError, match="> 0"):
        emphasised_stats(base, {"ric": 0.0})


def test_train_budget_counts_training_time_over_resumes(tmp_path):
    cfg = TrainConfig(steps=5, batch=4, ckpt_every=100, bucket=2, warmup=2, model=dict(TINY),
                      val_batches=0, text_encoder="hash-8")
    tr = Trainer(cfg, tiny_data(), tmp_path / "run")
    tr.run(progress=False, train_budget_s=0.0)
    assert tr.step == 0
    tr.run(max_steps=2, progress=False, train_budget_s=1e9)
    assert tr.step == 2 and tr.elapsed > 0
    again = Trainer(cfg, tiny_data(), tmp_path / "run")
    again.load()
    again.run(progress=False, train_budget_s=again.elapsed)  # budget already spent: nothing more
    assert again.step == 2
    again.run(progress=False, train_budget_s=1e9)
    assert again.step == 5
