"""``--device`` through sampling, training and the bench, checked on the CPU (no GPU here).

A fake device (``cuda:7``) is threaded through: ``Tensor.to`` / ``Module.to`` calls that target it are
recorded and leave the object on the CPU, so the real code runs end to end and the test sees exactly
what was placed on the device. The CPU default stays bit-identical to an explicit ``device="cpu"``."""

from __future__ import annotations

import argparse

import numpy as np
import pytest
import torch
from test_prior_train import TINY, _Stats, tiny_data

from mic_sim.cli import main
from mic_sim.prior.train import TrainConfig, Trainer

FAKE = torch.device("cuda", 7)
pytestmark = pytest.mark.filterwarnings("ignore:User provided device_type of 'cuda'")


@pytest.fixture(autouse=True)
def _one_thread(one_thread):
    """One torch thread for every test here (conftest.one_thread)."""


@pytest.fixture
def fake_device(monkeypatch):
    """Record what is moved to FAKE (and leave it where it is)."""
    moved: dict[str, list] = {"tensors": [], "modules": []}
    tensor_to, module_to = torch.Tensor.to, torch.nn.Module.to

    def target(args, kwargs):
        d = kwargs.get("device", args[0] if args else None)
        return torch.device(d) if isinstance(d, (str, torch.device)) else None

    def t_to(self, *args, **kwargs):
        if target(args, kwargs) == FAKE:
            moved["tensors"].append(self)
            return self
        return tensor_to(self, *args, **kwargs)

    def m_to(self, *args, **kwargs):
        if target(args, kwargs) == FAKE:
            moved["modules"].append(self)
            return self
        return module_to(self, *args, **kwargs)

    monkeypatch.setattr(torch.Tensor, "to", t_to)
    monkeypatch.setattr(torch.nn.Module, "to", m_to)
    return moved



def _cfg(**kw):
    return TrainConfig(steps=2, batch=4, bucket=2, warmup=1, ckpt_every=2, model=dict(TINY), val_batches=1,
                       text_encoder="hash-8", foot_contact_weight=1.0, velocity_weight=0.5, **kw)


def test_trainer_puts_model_ema_loss_and_every_batch_on_its_device(fake_device, tmp_path):
    tr = Trainer(_cfg(), tiny_data(), tmp_path / "run", tiny_data(seed=1), stats=_Stats(), device="cuda:7")
    assert tr.device == FAKE
    for module in (tr.model, tr.ema, tr.geometric):
        assert any(m is module for m in fake_device["modules"])
    calls = []
    tr.model.register_forward_pre_hook(lambda m, args: calls.append(args))
    fake_device["tensors"].clear()
    tr._train_step()
    moved = {id(t) for t in fake_device["tensors"]}
    assert len(fake_device["tensors"]) == 6  # x0, lengths, text embeddings, t, noise, condition mask
    _, t, emb, keep, lengths = calls[0]
    assert {id(t), id(emb), id(keep), id(lengths)} <= moved  # what the denoiser got is what was moved
    fake_device["tensors"].clear()
    assert np.isfinite(tr.val_loss())
    assert len(fake_device["tensors"]) == 6  # one validation batch, the same six
    assert tr.prior().device.type == "cpu"  # the EMA prior for evaluation and saving is a CPU copy


def test_the_cpu_default_is_bit_identical_to_an_explicit_cpu(tmp_path):
    runs = []
    for k, kw in enumerate(({}, {"device": "cpu"})):
        tr = Trainer(_cfg(), tiny_data(), tmp_path / str(k), tiny_data(seed=1), stats=_Stats(), **kw)
        tr.run(progress=False)
        runs.append(tr)
    a, b = runs
    assert [r["loss"] for r in a.rows] == [r["loss"] for r in b.rows]
    assert [r["val_loss"] for r in a.rows] == [r["val_loss"] for r in b.rows]
    for (k, v), w in zip(a.ema.state_dict().items(), b.ema.state_dict().values()):
        assert torch.equal(v, w), k


def test_prior_train_generate_and_evaluate_take_device(hml, tmp_path, monkeypatch):
    from mic_sim.prior import evaluate as evaluate_mod
    from mic_sim.prior import generate as generate_mod
    from mic_sim.prior import train as train_mod

    seen = {}

    class Recording(train_mod.Trainer):
        def __init__(self, *args, device="cpu", **kw):
            seen["train"] = device
            super().__init__(*args, **kw)  # on the CPU: only where it was asked to go is checked here

    monkeypatch.setattr(train_mod, "Trainer", Recording)
    rc = main(["prior", "train", "--data", str(hml), "--out", str(tmp_path / "run"), "--steps", "1",
               "--batch", "4", "--latent-dim", "16", "--layers", "1", "--heads", "2", "--ff-size", "32",
               "--text-encoder", "hash-16", "--ckpt-every", "1", "--threads", "1", "--no-progress",
               "--eval-every", "0", "--device", "cuda:7"])
    assert rc == 0 and seen["train"] == "cuda:7"

    real_load = generate_mod.load_prior

    def load_recording(path=None, device="cpu", text_encoder=None):
        seen["generate"] = device
        return real_load(path, "cpu", text_encoder)

    monkeypatch.setattr(generate_mod, "load_prior", load_recording)
    rc = main(["generate", "--prompt", "a person walks", "--n", "1", "--length", "20", "--steps", "2",
               "--prior", str(tmp_path / "run" / "prior.pt"), "--threads", "1", "--no-plot",
               "--device", "cuda:7", "--out", str(tmp_path / "gen")])
    assert rc == 0 and seen["generate"] == "cuda:7"

    class Stop(Exception):
        pass

    def refuse(spec=None, device="cpu", text_encoder=None):
        seen["evaluate"] = device
        raise Stop

    monkeypatch.setattr(evaluate_mod, "load_prior", refuse)
    with pytest.raises(Stop):
        main(["prior", "evaluate", "--data", str(hml), "--device", "cuda:7"])
    assert seen["evaluate"] == "cuda:7"


def test_bench_device_reaches_the_cells_prior_and_ray(monkeypatch):
    from mic_sim.bench import bench_cli, hooks
    from mic_sim.bench.grid import BenchConfig, stable_hash
    from mic_sim.prior import model as model_mod

    gpu = BenchConfig(protocol="cpu", device="cuda:7").cell_config("HSI-3", "mic")
    cpu = BenchConfig(protocol="cpu").cell_config("HSI-3", "mic")
    assert gpu["device"] == "cuda:7" and stable_hash(gpu) != stable_hash(cpu)
    seen = []
    monkeypatch.setattr(model_mod, "load_prior", lambda spec=None, device="cpu", **kw: seen.append(device))
    hooks._prior.cache_clear()
    try:
        hooks._prior(gpu["prior"], gpu["device"])  # what bench_cell calls with its config
    finally:
        hooks._prior.cache_clear()
    assert seen == ["cuda:7"]
    parser = argparse.ArgumentParser()
    bench_cli.register_bench(parser.add_subparsers(dest="cmd"))
    args = parser.parse_args(["run", "--executor", "ray", "--device", "cuda", "--ray-address", "HEAD:6379"])
    assert bench_cli._config_from_args(args).device == "cuda"
    assert bench_cli._executor_kwargs(args) == {"address": "HEAD:6379", "gpus_per_cell": 1.0}  # Ray: a GPU
    args = parser.parse_args(["run", "--executor", "ray", "--device", "cuda", "--ray-gpus-per-cell", "0.25"])
    assert bench_cli._executor_kwargs(args)["gpus_per_cell"] == 0.25
    assert bench_cli._executor_kwargs(parser.parse_args(["run", "--executor", "ray"]))["gpus_per_cell"] == 0.0
