"""Training of the prior: masked x0 MSE (MDM), AdamW, EMA, atomic checkpoints, exact resume.

Every step's randomness (clip choice, crops, captions, t, noise, condition dropout, dropout) is derived
from ``(seed, step)``, so an interrupted and resumed run reproduces an uninterrupted one bit for bit
(given the same thread count). Batches are length-bucketed: a chunk of ``batch * bucket`` crops is
drawn, sorted by length and split into ``bucket`` batches, so padding costs little compute.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from .denoiser import Denoiser, DenoiserConfig, build_denoiser
from .diffusion import GaussianDiffusion
from .geometric import GeometricLoss
from .model import MotionPrior
from .text import MiniLMTextEncoder, TextEncoder, get_text_encoder

__all__ = ["TrainConfig", "TrainData", "Trainer", "plot_loss_curve"]


@dataclass
class TrainConfig:
    steps: int = 4000
    batch: int = 32
    lr: float = 2e-4
    weight_decay: float = 0.0
    warmup: int = 200
    lr_min_ratio: float = 0.1  # cosine decay to lr * this at the last step
    grad_clip: float = 1.0
    ema_beta: float = 0.999
    seed: int = 0
    min_len: int = 40
    max_len: int = 196
    full_clip_prob: float = 0.5  # else a random crop of U[min_len, clip length] rows
    bucket: int = 8
    ckpt_every: int = 200
    val_batches: int = 2
    text_encoder: str = "minilm"
    bf16: bool = False
    loss_weighting: str = "x0"  # "x0" (MDM) or "v" (x0 MSE / (1 - ab_t); see GaussianDiffusion.training_loss)
    foot_contact_weight: float = 0.0  # MDM's L_foot on decoded joints, (m/s)^2 (prior/geometric.py)
    velocity_weight: float = 0.0  # MDM's L_vel on decoded joints, (m/s)^2
    bone_weight: float = 0.0  # bone-length error of decoded joints, per m^2 (prior/geometric.py)
    # Clip sampling weight per data source (default 1): a clip of source s is drawn with probability
    # proportional to source_weights.get(s, 1). The crawl / duck / get-up clips are well under 1 % of
    # the minutes, so without oversampling the prior would see them a few times in a whole run.
    source_weights: dict = field(default_factory=dict)
    # Loss weight per feature group of the x0 MSE (motion.features.FEATURE_SLICES names, plus "root"
    # for rot_vel + lin_vel + root_y); unnamed groups weigh 1. The decode uses only the root and ric
    # channels, 67 of 263, and errors of the 3 root-velocity channels integrate over the motion.
    group_weights: dict = field(default_factory=dict)
    # Emphasis per feature group: the group's std is divided by this factor before training, so its
    # channels have that much more variance in features_norm (GMD scales the root channels x10 for
    # this). Diffusion noise and the denoiser's residual error are roughly uniform per channel in
    # features_norm, so an emphasised group ends up that many times more precise in metres. The
    # changed std is the prior's stats (shipped in its checkpoint): downstream code sees no difference.
    emphasis: dict = field(default_factory=dict)
    eval_every: int = 0  # steps between gait evaluations of the EMA model (0: never; see prior/gait_eval.py)
    model: dict = field(default_factory=lambda: DenoiserConfig().to_dict())

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"unknown TrainConfig keys {sorted(unknown)}")
        return cls(**d)


def _seed_of(*parts: int) -> int:
    return int(np.random.default_rng([abs(int(p)) for p in parts]).integers(0, 2**62))


class TrainData:
    """Normalised clips of one split plus a caption-embedding table."""

    def __init__(
        self,
        features: list[np.ndarray],
        captions: list[list[str]],
        stats,
        text_encoder: TextEncoder,
        min_len: int = 40,
        max_len: int = 196,
        sources: list[str] | None = None,
    ):
        if sources is not None and len(sources) != len(features):
            raise ValueError(f"{len(sources)} sources for {len(features)} clips")
        keep = [k for k, f in enumerate(features) if len(f) >= min_len and len(captions[k]) > 0]
        if not keep:
            raise ValueError(f"no clip has >= {min_len} feature rows and a caption")
        self.dropped = len(features) - len(keep)
        mean, std = np.asarray(stats.mean, np.float32), np.asarray(stats.std, np.float32)
        self.clips = [((features[k] - mean) / std).astype(np.float32) for k in keep]
        if not all(np.isfinite(c).all() for c in self.clips):
            raise ValueError("training features contain NaN/inf")
        uniq = sorted({c for k in keep for c in captions[k]})
        index = {c: i for i, c in enumerate(uniq)}
        self.caption_ids = [[index[c] for c in captions[k]] for k in keep]
        self.captions = uniq
        self.text_emb = text_encoder.encode(uniq).float()
        self.lengths = np.array([len(c) for c in self.clips])
        self.min_len, self.max_len = min_len, max_len
        self.sources = [sources[k] for k in keep] if sources is not None else ["unknown"] * len(keep)
        self.probs: np.ndarray | None = None  # clip sampling probabilities; None = uniform

    def set_source_weights(self, weights: dict[str, float]) -> None:
        """Draw clips with probability proportional to ``weights.get(source, 1)`` (see TrainConfig)."""
        if not weights:
            self.probs = None
            return
        if any(float(v) < 0 for v in weights.values()):
            raise ValueError(f"source weights must be >= 0, got {weights}")
        w = np.array([float(weights.get(s, 1.0)) for s in self.sources])
        if w.sum() <= 0:
            raise ValueError(f"source weights {weights} leave no clip to draw")
        self.probs = w / w.sum()

    def source_shares(self) -> dict[str, float]:
        """Expected share of the drawn clips per source under the current weights."""
        p = self.probs if self.probs is not None else np.full(len(self.clips), 1.0 / len(self.clips))
        out: dict[str, float] = {}
        for s, q in zip(self.sources, p):
            out[s] = out.get(s, 0.0) + float(q)
        return dict(sorted(out.items()))

    @classmethod
    def from_dir(cls, data_dir, split: str, text_encoder: TextEncoder, min_len=40, max_len=196,
                 stats=None) -> TrainData:
        """The clips of one split, normalised with ``stats`` (default: the folder's stats.npz)."""
        try:
            from mic_sim.data import MotionDataset
        except ImportError:  # the package __init__ may not re-export it
            from mic_sim.data.dataset import MotionDataset
        from mic_sim.motion.stats import FeatureStats

        ds = MotionDataset(data_dir, split)
        stats = stats if stats is not None else FeatureStats.load(Path(data_dir) / "stats.npz")
        return cls(ds.feature_list(), ds.captions, stats, text_encoder, min_len, max_len, ds.sources)

    def __len__(self) -> int:
        return len(self.clips)

    def batch(self, seed: int, step: int, batch: int, bucket: int = 8, full_clip_prob: float = 0.5):
        """(x0 (B,F,263), lengths (B,), text_emb (B,D)) of training step ``step`` (stateless)."""
        chunk, k = divmod(step, bucket)
        rng = np.random.default_rng([abs(seed), chunk, 7])
        n = batch * bucket
        if self.probs is None:
            clip = rng.integers(0, len(self.clips), n)
        else:
            clip = rng.choice(len(self.clips), size=n, p=self.probs)
        clen = np.minimum(self.lengths[clip], self.max_len)
        lo = np.minimum(self.min_len, clen)
        crop = rng.integers(lo, clen + 1)
        full = rng.random(n) < full_clip_prob
        length = np.where(full, clen, crop)
        start = (rng.random(n) * (self.lengths[clip] - length + 1)).astype(int)
        cap = [ids[int(u * len(ids))] for ids, u in zip((self.caption_ids[c] for c in clip), rng.random(n))]
        order = np.argsort(length, kind="stable")
        groups = order.reshape(bucket, batch)[rng.permutation(bucket)]
        sel = groups[k]
        frames = int(length[sel].max())
        x0 = np.zeros((batch, frames, self.clips[0].shape[1]), np.float32)
        for r, j in enumerate(sel):
            x0[r, : length[j]] = self.clips[clip[j]][start[j] : start[j] + length[j]]
        return (
            torch.from_numpy(x0),
            torch.from_numpy(length[sel].astype(np.int64)),
            self.text_emb[torch.as_tensor([cap[j] for j in sel])],
        )


def channel_weights(group_weights: dict[str, float], dim: int = 263) -> torch.Tensor:
    """(263,) loss weights from per-group weights (see ``TrainConfig.group_weights``)."""
    from mic_sim.motion.features import FEATURE_SLICES

    slices = {**FEATURE_SLICES, "root": slice(0, 4)}
    unknown = set(group_weights) - set(slices)
    if unknown:
        raise ValueError(f"unknown feature groups {sorted(unknown)}; known: {sorted(slices)}")
    w = torch.ones(dim)
    for name in sorted(group_weights, key=lambda n: n != "root"):  # "root" first, named parts win
        w[slices[name]] = float(group_weights[name])
    if (w < 0).any() or w.sum() <= 0:
        raise ValueError(f"group weights {group_weights} must be >= 0 and not all 0")
    return w


def emphasised_stats(stats, emphasis: dict[str, float]):
    """``FeatureStats`` whose std is divided by ``emphasis[group]`` on each named group (see TrainConfig)."""
    from mic_sim.motion.features import FEATURE_SLICES
    from mic_sim.motion.stats import FeatureStats

    if not emphasis:
        return stats
    slices = {**FEATURE_SLICES, "root": slice(0, 4)}
    unknown = set(emphasis) - set(slices)
    if unknown:
        raise ValueError(f"unknown feature groups {sorted(unknown)}; known: {sorted(slices)}")
    std = np.asarray(stats.std, np.float32).copy()
    for name in sorted(emphasis, key=lambda n: n != "root"):
        f = float(emphasis[name])
        if not f > 0:
            raise ValueError(f"emphasis factors must be > 0, got {emphasis}")
        std[slices[name]] = np.asarray(stats.std, np.float32)[slices[name]] / f
    return FeatureStats(np.asarray(stats.mean, np.float32), std)


def _lr_at(cfg: TrainConfig, step: int) -> float:
    if step < cfg.warmup:
        return cfg.lr * (step + 1) / cfg.warmup
    frac = min(1.0, (step - cfg.warmup) / max(1, cfg.steps - cfg.warmup))
    return cfg.lr * (cfg.lr_min_ratio + (1 - cfg.lr_min_ratio) * 0.5 * (1 + math.cos(math.pi * frac)))


def plot_loss_curve(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = np.array([r["step"] for r in rows])
    loss = np.array([r["loss"] for r in rows])
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(steps, loss, lw=0.5, alpha=0.4, label="train (per step)")
    if len(loss) >= 20:
        w = max(10, len(loss) // 50)
        ax.plot(steps[w - 1 :], np.convolve(loss, np.ones(w) / w, "valid"), label=f"train (mean of {w})")
    val = [(r["step"], r["val_loss"]) for r in rows if r.get("val_loss") not in (None, "")]
    if val:
        ax.plot(*zip(*val), "o-", label="val (EMA model)")
    ax.set_xlabel("step")
    ax.set_ylabel("masked x0 MSE (normalised)")
    ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    os.replace(tmp, path)


class Trainer:
    """``Trainer(cfg, train_data, out_dir, val_data=None).run()``; resumable from ``out_dir/last.pt``."""

    def __init__(
        self,
        cfg: TrainConfig,
        data: TrainData,
        out_dir,
        val_data: TrainData | None = None,
        stats=None,
        text_encoder: TextEncoder | None = None,
        info: dict | None = None,
        evaluator=None,
        device="cpu",
    ):
        """``evaluator(prior) -> dict`` (e.g. ``prior.gait_eval.gait_eval``) runs on the EMA prior every
        ``cfg.eval_every`` steps; its results, keyed by step, are the curve in ``gait_curve.json``.

        ``device``: where the model, its EMA, the geometric loss and every batch live (``cuda``). The
        per-step randomness is still drawn on the CPU and moved, so a step draws the same t, noise and
        condition mask on every device; on the CPU (the default) nothing moves at all."""
        self.device = torch.device(device)
        self.cfg, self.data, self.val = cfg, data, val_data
        self.evaluator = evaluator
        data.set_source_weights(cfg.source_weights)
        self.out = Path(out_dir)
        self.stats = stats
        self.text_encoder = text_encoder or get_text_encoder(cfg.text_encoder)
        self.info = dict(info or {})
        self.diffusion = GaussianDiffusion(1000)
        mcfg = DenoiserConfig.from_dict(cfg.model)
        if mcfg.text_dim != data.text_emb.shape[1]:
            raise ValueError(f"model text_dim {mcfg.text_dim} != text embeddings {data.text_emb.shape[1]}")
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(_seed_of(cfg.seed, 0xC0FFEE))
            self.model = build_denoiser(mcfg)
        self.ema = build_denoiser(mcfg).eval()
        self.ema.load_state_dict(self.model.state_dict())
        self.model.to(self.device)
        self.ema.to(self.device)
        for p in self.ema.parameters():
            p.requires_grad_(False)
        self.opt = torch.optim.AdamW(self.model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        self.geometric = None
        if cfg.foot_contact_weight > 0 or cfg.velocity_weight > 0 or cfg.bone_weight > 0:
            if stats is None:
                raise ValueError("geometric losses need the feature stats (mean/std) to decode joints")
            self.geometric = GeometricLoss(
                stats.mean, stats.std, cfg.foot_contact_weight, cfg.velocity_weight,
                bone_weight=cfg.bone_weight,
            ).to(self.device)
        self.channel_weights = channel_weights(cfg.group_weights) if cfg.group_weights else None
        self.step = 0
        self.rows: list[dict] = []
        self.curve: list[dict] = []  # {"step", "elapsed_s", "eval_s", "result"} of the evaluator
        self.elapsed = 0.0
        self._stop = False

    # -- one step -----------------------------------------------------------------------------
    def _train_step(self) -> float:
        cfg, step = self.cfg, self.step
        x0, lengths, emb = self.data.batch(cfg.seed, step, cfg.batch, cfg.bucket, cfg.full_clip_prob)
        g = torch.Generator().manual_seed(_seed_of(cfg.seed, step, 1))
        t = torch.randint(0, self.diffusion.num_timesteps, (cfg.batch,), generator=g)
        noise = torch.randn(x0.shape, generator=g)
        keep = torch.rand(cfg.batch, generator=g) >= self.model.config.cond_mask_prob
        x0, lengths, emb, t, noise, keep = (v.to(self.device) for v in (x0, lengths, emb, t, noise, keep))
        for group in self.opt.param_groups:
            group["lr"] = _lr_at(cfg, step)
        self.model.train()
        # dropout draws from the global RNG: fork it so the step is reproducible and nothing leaks
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(_seed_of(cfg.seed, step, 2))
            with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=cfg.bf16):
                loss = self.diffusion.training_loss(
                    lambda xt, tt: self.model(xt, tt, emb, keep, lengths).float(),
                    x0,
                    lengths,
                    t,
                    noise,
                    cfg.loss_weighting,
                    extra=self.geometric,
                    channel_weights=self.channel_weights,
                ).mean()
            self.opt.zero_grad(set_to_none=True)
            loss.backward()
        if cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), cfg.grad_clip)
        self.opt.step()
        beta = min(cfg.ema_beta, (1 + step) / (10 + step))
        with torch.no_grad():
            for pe, pm in zip(self.ema.parameters(), self.model.parameters()):
                pe.mul_(beta).add_(pm.detach(), alpha=1 - beta)
        self.step += 1
        return loss.item()

    @torch.no_grad()
    def val_loss(self) -> float | None:
        if self.val is None or self.cfg.val_batches <= 0:
            return None
        losses = []
        for k in range(self.cfg.val_batches):
            x0, lengths, emb = self.val.batch(12345, k, self.cfg.batch, 1, 1.0)
            g = torch.Generator().manual_seed(1000 + k)
            t = torch.randint(0, self.diffusion.num_timesteps, (x0.shape[0],), generator=g)
            noise = torch.randn(x0.shape, generator=g)
            keep = torch.ones(x0.shape[0], dtype=torch.bool)
            x0, lengths, emb, t, noise, keep = (v.to(self.device) for v in (x0, lengths, emb, t, noise, keep))
            losses.append(
                self.diffusion.training_loss(
                    lambda xt, tt, e=emb, m=keep, n=lengths: self.ema(xt, tt, e, m, n), x0, lengths, t, noise
                )
                .mean()
                .item()
            )
        return float(np.mean(losses))

    def evaluate(self) -> dict:
        """Run the evaluator on the EMA prior now and append the result to the curve."""
        if self.evaluator is None:
            raise ValueError("no evaluator was given to the Trainer")
        t0 = time.time()
        with torch.random.fork_rng(devices=[]):  # sampling must not move the training RNG state
            result = self.evaluator(self.prior())
        self.curve = [c for c in self.curve if c["step"] != self.step]
        self.curve.append({"step": self.step, "elapsed_s": round(self.elapsed, 1),
                           "eval_s": round(time.time() - t0, 1), "result": result})
        return result

    # -- persistence --------------------------------------------------------------------------
    def prior(self) -> MotionPrior:
        info = {
            **self.info,
            "steps": self.step,
            "train_config": asdict(self.cfg),
            "final_train_loss_mean100": float(np.mean([r["loss"] for r in self.rows[-100:]]))
            if self.rows
            else None,
            "last_val_loss": next(
                (r["val_loss"] for r in reversed(self.rows) if r.get("val_loss") is not None), None
            ),
            "train_wall_s": self.elapsed,
            "weights": "EMA",
        }
        den = build_denoiser(self.ema.config)
        den.load_state_dict(self.ema.state_dict())
        return MotionPrior(den, self.text_encoder, self.diffusion, self.stats, info)

    def save(self) -> None:
        self.out.mkdir(parents=True, exist_ok=True)
        ckpt = {
            "kind": "mic_sim.prior/train-v1",
            "step": self.step,
            "elapsed": self.elapsed,
            "train_config": asdict(self.cfg),
            "model": self.model.state_dict(),
            "ema": self.ema.state_dict(),
            "opt": self.opt.state_dict(),
            "rows": self.rows,
            "curve": self.curve,
            "prior": self.prior().state(half=False),
        }
        tmp = self.out / "last.pt.tmp"
        torch.save(ckpt, tmp)
        os.replace(tmp, self.out / "last.pt")
        self.prior().save(self.out / "prior.pt", half=True)
        with open(self.out / "loss.csv.tmp", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=["step", "loss", "lr", "elapsed_s", "val_loss"])
            w.writeheader()
            w.writerows(self.rows)
        os.replace(self.out / "loss.csv.tmp", self.out / "loss.csv")
        if self.rows:
            try:
                plot_loss_curve(self.rows, self.out / "loss.png")
            except Exception as err:  # a plotting failure must not kill a long run
                print(f"warning: loss plot failed: {err}")
        if self.curve:
            write_json(self.out / "gait_curve.json", self.curve)
            try:
                from .plotting import plot_gait_curve

                plot_gait_curve(self.curve, self.out / "gait_curve.png")
            except Exception as err:
                print(f"warning: gait curve plot failed: {err}")

    def load(self, path=None) -> None:
        path = Path(path or self.out / "last.pt")
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
        if ckpt.get("kind") != "mic_sim.prior/train-v1":
            raise ValueError(f"{path} is not a training checkpoint")
        saved = TrainConfig.from_dict(ckpt["train_config"])
        if saved.model != self.cfg.model or saved.seed != self.cfg.seed or saved.batch != self.cfg.batch:
            raise ValueError("resume: model config, seed or batch differ from the checkpoint's")
        self.model.load_state_dict(ckpt["model"])
        self.ema.load_state_dict(ckpt["ema"])
        self.opt.load_state_dict(ckpt["opt"])
        self.step, self.elapsed, self.rows = int(ckpt["step"]), float(ckpt["elapsed"]), list(ckpt["rows"])
        self.curve = list(ckpt.get("curve", []))
        # the warm start's provenance lives in info, which the command rebuilds on resume: keep it
        saved_init = ckpt.get("prior", {}).get("info", {}).get("init_from")
        if saved_init is not None:
            self.info.setdefault("init_from", saved_init)

    def init_from(self, path) -> None:
        """Warm start: copy model and EMA weights of another training checkpoint (same shapes); the
        optimiser, step and loss history start fresh.

        ``path`` may also be an exported prior (``prior.pt``, the shipped ``default.pt``): its EMA
        weights (fp16 when exported with ``half=True``) seed both the model and the EMA. This is how a
        new machine, or a user, continues training without the run's ``last.pt``; the fp16 rounding
        (relative 5e-4) is far below one Adam step at the learning rates we use."""
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
        if ckpt.get("kind") == "mic_sim.prior/train-v1":
            sources = {"model": ckpt["model"], "ema": ckpt["ema"]}
            step, model_cfg, weights = int(ckpt["step"]), ckpt["train_config"]["model"], "training checkpoint"
        elif ckpt.get("format") == "mic_sim.prior/v1":
            if DenoiserConfig.from_dict(ckpt["config"]) != self.ema.config:
                raise ValueError(
                    f"init_from: {path} is a prior with another model config ({ckpt['config']}); "
                    "pass the same --arch/width options it was trained with"
                )
            if ckpt["text_encoder"]["name"] != self.text_encoder.name:
                raise ValueError(
                    f"init_from: {path} was trained with text encoder {ckpt['text_encoder']['name']!r}, "
                    f"this run uses {self.text_encoder.name!r}"
                )
            state = {k: v.float() for k, v in ckpt["state_dict"].items()}
            sources = {"model": state, "ema": state}
            step, model_cfg = int(ckpt.get("info", {}).get("steps", 0)), ckpt["config"]
            weights = "exported prior (EMA weights)"
        else:
            raise ValueError(f"{path} is neither a training checkpoint nor an exported prior")
        # strict=False only for modules the new config adds (zero-initialised temporal convs)
        for mod, key in ((self.model, "model"), (self.ema, "ema")):
            missing, unexpected = mod.load_state_dict(sources[key], strict=False)
            if unexpected or any(
                not k.startswith(("temporal_in.", "temporal_out.", "skip_filter.", "skip_gain.", "hp_filter.",
                                  "hp_gain.", "mix.", "mix_gain."))
                for k in missing
            ):
                raise ValueError(
                    f"init_from: incompatible weights (missing {missing}, unexpected {unexpected})"
                )
        self.info["init_from"] = {
            "path": Path(path).name,  # no machine paths in a shipped checkpoint
            "step": step,
            "model": model_cfg,
            "weights": weights,
        }

    # -- loop ---------------------------------------------------------------------------------
    def run(
        self,
        max_steps: int | None = None,
        progress: bool = True,
        time_budget_s: float | None = None,
        train_budget_s: float | None = None,
    ) -> None:
        """Train up to ``cfg.steps`` (or ``max_steps`` more steps), checkpointing every ``ckpt_every``.

        ``time_budget_s`` stops this call after that much wall time; ``train_budget_s`` stops the run
        once its total training time (``elapsed``: optimiser steps only, summed over resumes) reaches
        it, the budget a bake-off gives every design."""
        from tqdm import tqdm

        end = self.cfg.steps if max_steps is None else min(self.cfg.steps, self.step + max_steps)
        old = {}
        for sig in (signal.SIGTERM, signal.SIGINT):
            try:
                old[sig] = signal.signal(sig, lambda *_: setattr(self, "_stop", True))
            except ValueError:  # not the main thread
                pass
        t_start = time.time()
        bar = tqdm(total=end, initial=self.step, disable=not progress, dynamic_ncols=True, desc="train")
        try:
            while self.step < end and not self._stop and not (
                train_budget_s is not None and self.elapsed >= train_budget_s
            ):
                t0 = time.time()
                loss = self._train_step()
                self.elapsed += time.time() - t0
                if not math.isfinite(loss):
                    raise FloatingPointError(f"loss became {loss} at step {self.step}")
                row = {
                    "step": self.step,
                    "loss": loss,
                    "lr": self.opt.param_groups[0]["lr"],
                    "elapsed_s": round(self.elapsed, 2),
                    "val_loss": None,
                }
                self.rows.append(row)
                bar.update(1)
                bar.set_postfix(loss=f"{loss:.4f}", lr=f"{row['lr']:.1e}")
                every = self.cfg.eval_every
                evaluate = bool(self.evaluator and every and self.step % every == 0)
                if evaluate:
                    self.evaluate()
                if evaluate or self.step % self.cfg.ckpt_every == 0 or self.step == end:
                    row["val_loss"] = self.val_loss()
                    self.save()
                if time_budget_s is not None and time.time() - t_start > time_budget_s:
                    break
                if train_budget_s is not None and self.elapsed >= train_budget_s:
                    break
        finally:
            bar.close()
            if self.rows and (self.step % self.cfg.ckpt_every):  # interrupted between checkpoints
                self.save()
            for sig, h in old.items():
                signal.signal(sig, h)


def make_text_encoder(name: str, cache_path=None) -> TextEncoder:
    if name == "minilm":
        return MiniLMTextEncoder(cache_path=cache_path)
    return get_text_encoder(name)


def write_json(path: Path, obj) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, default=str))
    os.replace(tmp, path)


def measure_speed(
    widths, frames, layers: int = 4, batch: int = 32, steps: int = 3, threads: int = 2, bf16: bool = False
) -> list[dict]:
    """Seconds per training step (forward + backward + AdamW) for each width (ff = 4·width) and length."""
    torch.set_num_threads(threads)
    rows = []
    for d in widths:
        cfg = DenoiserConfig(latent_dim=d, layers=layers, ff_size=4 * d)
        model = Denoiser(cfg).train()
        opt = torch.optim.AdamW(model.parameters(), 1e-4)
        for f in frames:
            g = torch.Generator().manual_seed(0)
            x = torch.randn(batch, f, cfg.nfeats, generator=g)
            t = torch.randint(0, 1000, (batch,), generator=g)
            emb = torch.randn(batch, cfg.text_dim, generator=g)
            lengths = torch.full((batch,), f)
            times = []
            for k in range(steps + 1):
                t0 = time.perf_counter()
                with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                    loss = ((model(x, t, emb, None, lengths).float() - x) ** 2).mean()
                opt.zero_grad()
                loss.backward()
                opt.step()
                if k:
                    times.append(time.perf_counter() - t0)
            rows.append(
                {
                    "width": d,
                    "layers": layers,
                    "ff": 4 * d,
                    "frames": f,
                    "batch": batch,
                    "bf16": bf16,
                    "s_per_step": round(float(np.median(times)), 3),
                }
            )
    return rows
