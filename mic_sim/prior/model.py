"""``MotionPrior``: denoiser + text encoder + diffusion + feature stats, with save/load and sampling."""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from .denoiser import Denoiser, DenoiserConfig, build_denoiser, cfg_x0
from .diffusion import GaussianDiffusion
from .sampler import DDIMScheduler, sample_loop
from .text import TextEncoder, get_text_encoder

__all__ = [
    "MotionPrior",
    "load_prior",
    "default_checkpoint_path",
    "convert_official_state_dict",
    "load_official_mdm",
    "CHECKPOINT_FORMAT",
]

CHECKPOINT_FORMAT = "mic_sim.prior/v1"
CHECKPOINT_DIR = Path(__file__).resolve().parent / "checkpoints"


def default_checkpoint_path() -> Path:
    """``$MIC_SIM_PRIOR`` if set, else the shipped ``mic_sim/prior/checkpoints/default.pt``."""
    env = os.environ.get("MIC_SIM_PRIOR")
    return Path(env) if env else CHECKPOINT_DIR / "default.pt"


def _stats_arrays(stats) -> tuple[np.ndarray, np.ndarray]:
    if stats is None:
        return np.zeros(263, np.float32), np.ones(263, np.float32)
    if isinstance(stats, (tuple, list)):
        mean, std = stats
    else:
        mean, std = stats.mean, stats.std
    mean = np.asarray(mean, np.float32).reshape(-1)
    std = np.asarray(std, np.float32).reshape(-1)
    if mean.shape != std.shape or not np.all(np.isfinite(std)) or np.any(std <= 0):
        raise ValueError("stats: mean/std must have equal shapes and std must be finite and > 0")
    return mean, std


class MotionPrior:
    """A text-to-motion diffusion prior over features_norm (N, F, 263).

    ``stats``: a ``mic_sim.motion.FeatureStats`` (or ``(mean, std)``) turning features_norm back into raw
    features; identity when None (tests only).
    """

    def __init__(
        self,
        denoiser: Denoiser,
        text_encoder: TextEncoder,
        diffusion: GaussianDiffusion | None = None,
        stats=None,
        info: dict | None = None,
    ):
        if text_encoder.dim != denoiser.config.text_dim:
            raise ValueError(
                f"text encoder dim {text_encoder.dim} != denoiser text_dim {denoiser.config.text_dim}"
            )
        self.denoiser = denoiser.eval()
        self.text_encoder = text_encoder
        self.diffusion = diffusion or GaussianDiffusion()
        self.mean, self.std = _stats_arrays(stats)
        self.info = dict(info or {})
        self.max_chunk = 512  # rows per denoiser call; larger candidate batches are split

    # -- basics -------------------------------------------------------------------------------
    @property
    def config(self) -> DenoiserConfig:
        return self.denoiser.config

    @property
    def device(self) -> torch.device:
        return next(self.denoiser.parameters()).device

    def to(self, device) -> MotionPrior:
        self.denoiser.to(device)
        return self

    @property
    def stats(self):
        from mic_sim.motion.stats import FeatureStats

        return FeatureStats(self.mean, self.std)

    def encode_text(self, prompts: Sequence[str]) -> torch.Tensor:
        return self.text_encoder.encode(list(prompts)).to(self.device, torch.float32)

    def x0_fn(
        self,
        text_emb: torch.Tensor,
        lengths: torch.Tensor | None = None,
        guidance: float | torch.Tensor = 2.5,
    ):
        """``fn(x_t (B·M, F, 263), t (B·M,)) -> x̂0`` with CFG; conditioning repeated motion-major."""
        b = text_emb.shape[0]
        g_vec = torch.as_tensor(guidance, dtype=torch.float32, device=text_emb.device)
        if g_vec.ndim == 1 and g_vec.shape[0] != b:
            raise ValueError(f"guidance has {g_vec.shape[0]} entries for {b} prompts")

        def fn(x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
            if x.shape[0] % b:
                raise ValueError(f"batch {x.shape[0]} is not a multiple of {b} prompts")
            m = x.shape[0] // b
            emb = torch.repeat_interleave(text_emb, m, 0) if m > 1 else text_emb
            ln = None if lengths is None else (torch.repeat_interleave(lengths, m, 0) if m > 1 else lengths)
            g = torch.repeat_interleave(g_vec, m, 0) if g_vec.ndim == 1 and m > 1 else g_vec
            g = float(g) if g.ndim == 0 else g
            if x.shape[0] <= self.max_chunk:
                return cfg_x0(self.denoiser, x, t, emb, g, ln)
            outs = []
            for a in range(0, x.shape[0], self.max_chunk):
                sl = slice(a, a + self.max_chunk)
                gs = g if isinstance(g, float) else g[sl]
                outs.append(cfg_x0(self.denoiser, x[sl], t[sl], emb[sl], gs, None if ln is None else ln[sl]))
            return torch.cat(outs)

        return fn

    # -- sampling -----------------------------------------------------------------------------
    def sample(
        self,
        prompts: Sequence[str] | str,
        lengths: Sequence[int] | int,
        seeds: Sequence[int] | int,
        steps: int | str = 50,
        eta: float = 0.0,
        guidance: float | Sequence[float] = 2.5,
        controller=None,
        init_noise: torch.Tensor | None = None,
        grad: bool = False,
    ) -> torch.Tensor:
        """DDIM sample features_norm ``(N, F, 263)``, F = max(lengths).

        ``prompts``/``lengths``/``seeds`` are per sample (a single value is broadcast; an int seed s
        gives seeds s, s+1, …). Sample k's noise comes from ``torch.Generator().manual_seed(seeds[k])``.
        Rows beyond a sample's length are kept as generated. ``controller(StepState) -> Control | None``
        is called at every step (the control seam). ``init_noise`` (N, F, 263) replaces x_T.
        """
        n = len(prompts) if not isinstance(prompts, str) else None
        if n is None:
            n = (
                len(lengths)
                if not isinstance(lengths, (int, np.integer))
                else (len(seeds) if not isinstance(seeds, (int, np.integer)) else 1)
            )
        prompts = [prompts] * n if isinstance(prompts, str) else list(prompts)
        lengths = [int(lengths)] * n if isinstance(lengths, (int, np.integer)) else [int(v) for v in lengths]
        seeds = (
            [int(seeds) + k for k in range(n)]
            if isinstance(seeds, (int, np.integer))
            else [int(s) for s in seeds]
        )
        if not (len(prompts) == len(lengths) == len(seeds) == n) or n == 0:
            raise ValueError(
                f"prompts ({len(prompts)}), lengths ({len(lengths)}) and seeds ({len(seeds)}) "
                f"must have the same non-zero length"
            )
        if min(lengths) < 1:
            raise ValueError(f"lengths must be >= 1, got {lengths}")
        frames = max(lengths)
        dev = self.device
        len_t = torch.tensor(lengths, dtype=torch.long, device=dev)
        g = (
            guidance
            if isinstance(guidance, (int, float))
            else torch.tensor(list(guidance), dtype=torch.float32, device=dev)
        )
        with torch.no_grad():
            emb = self.encode_text(prompts)
        gens = [torch.Generator().manual_seed(s) for s in seeds]
        sched = DDIMScheduler(self.diffusion, steps, eta)
        fn = self.x0_fn(emb, len_t if self.config.mask_frames else None, g)
        return sample_loop(
            fn,
            (n, frames, self.config.nfeats),
            sched,
            controller=controller,
            generator=gens,
            lengths=len_t,
            init_noise=init_noise,
            device=dev,
            grad=grad,
        )

    # -- decoding -----------------------------------------------------------------------------
    def to_features(self, features_norm: torch.Tensor) -> torch.Tensor:
        """features_norm -> raw features (torch, differentiable)."""
        mean = torch.as_tensor(self.mean, dtype=features_norm.dtype, device=features_norm.device)
        std = torch.as_tensor(self.std, dtype=features_norm.dtype, device=features_norm.device)
        return features_norm * std + mean

    def to_joints(self, features_norm: torch.Tensor) -> torch.Tensor:
        """features_norm ``(..., F, 263)`` -> joints ``(..., F, 22, 3)`` (torch, differentiable)."""
        from mic_sim.motion.features import decode

        if not torch.is_tensor(features_norm):
            features_norm = torch.as_tensor(np.asarray(features_norm), dtype=torch.float32)
        return decode(self.to_features(features_norm))

    # -- persistence --------------------------------------------------------------------------
    def state(self, half: bool = False) -> dict:
        sd = {
            k: (v.half() if half and v.is_floating_point() else v).detach().cpu().clone()
            for k, v in self.denoiser.state_dict().items()
        }
        return {
            "format": CHECKPOINT_FORMAT,
            "config": self.config.to_dict(),
            "state_dict": sd,
            "stats": {"mean": torch.from_numpy(self.mean), "std": torch.from_numpy(self.std)},
            "text_encoder": {"name": self.text_encoder.name, "dim": int(self.text_encoder.dim)},
            "diffusion": {"num_timesteps": self.diffusion.num_timesteps, "schedule": self.diffusion.schedule},
            "info": self.info,
        }

    def save(self, path: str | os.PathLike, half: bool = False) -> None:
        """Write a checkpoint atomically (``half``: fp16 weights, loaded back as fp32)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        torch.save(self.state(half), tmp)
        os.replace(tmp, path)

    @classmethod
    def from_state(cls, ckpt: dict, device="cpu", text_encoder: TextEncoder | None = None) -> MotionPrior:
        if ckpt.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"not a {CHECKPOINT_FORMAT} checkpoint (format={ckpt.get('format')!r})")
        config = DenoiserConfig.from_dict(ckpt["config"])
        den = build_denoiser(config)
        den.load_state_dict(
            {k: v.float() if v.is_floating_point() else v for k, v in ckpt["state_dict"].items()}
        )
        if text_encoder is None:
            text_encoder = get_text_encoder(ckpt["text_encoder"]["name"])
        diff = GaussianDiffusion(**ckpt.get("diffusion", {}))
        stats = (ckpt["stats"]["mean"].numpy(), ckpt["stats"]["std"].numpy())
        return cls(den, text_encoder, diff, stats, ckpt.get("info")).to(device)

    @classmethod
    def load(
        cls, path: str | os.PathLike, device="cpu", text_encoder: TextEncoder | None = None
    ) -> MotionPrior:
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"prior checkpoint {path} not found")
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
        if "prior" in ckpt and "format" not in ckpt:  # a training checkpoint: use its exported prior
            ckpt = ckpt["prior"]
        return cls.from_state(ckpt, device, text_encoder)


def load_prior(
    path: str | os.PathLike | None = None, device="cpu", text_encoder: TextEncoder | None = None
) -> MotionPrior:
    """Load a prior (default: ``$MIC_SIM_PRIOR`` or the shipped checkpoint)."""
    return MotionPrior.load(path if path is not None else default_checkpoint_path(), device, text_encoder)


# -- the official MDM checkpoint ------------------------------------------------------------------
_OFFICIAL_LAYER = re.compile(r"seqTransEncoder\.layers\.(\d+)\.")


def convert_official_state_dict(
    sd: dict, heads: int = 4, use_avg: bool = True
) -> tuple[DenoiserConfig, dict]:
    """Map an official MDM state dict (spec §2.4) to ``(DenoiserConfig, our state dict)``.

    Accepts the flat dict or the EMA wrapper ``{'model', 'model_avg'}`` (``model_avg`` preferred when
    ``use_avg``); drops ``clip_model.*`` and the two ``.pe`` buffers; every other key must map.
    ``heads`` is not recoverable from the shapes (official: 4).
    """
    if "model" in sd and isinstance(sd["model"], dict):
        sd = sd["model_avg"] if use_avg and isinstance(sd.get("model_avg"), dict) else sd["model"]
    sd = {
        k: v
        for k, v in sd.items()
        if not k.startswith("clip_model.") and not k.endswith("sequence_pos_encoder.pe")
    }
    try:
        d, nfeats = sd["input_process.poseEmbedding.weight"].shape
        text_dim = sd["embed_text.weight"].shape[1]
        ff = sd["seqTransEncoder.layers.0.linear1.weight"].shape[0]
    except KeyError as err:
        raise ValueError(f"not an MDM state dict: missing {err}") from err
    layers = 1 + max(int(m.group(1)) for k in sd if (m := _OFFICIAL_LAYER.match(k)))
    config = DenoiserConfig(
        nfeats=int(nfeats),
        latent_dim=int(d),
        layers=layers,
        heads=heads,
        ff_size=int(ff),
        dropout=0.1,
        text_dim=int(text_dim),
        cond_mask_prob=0.1,
        mask_frames=False,
    )
    with torch.device("meta"):  # key names only, no allocation
        expected = set(Denoiser(config).state_dict())
    unexpected = sorted(set(sd) - expected)
    missing = sorted(expected - set(sd))
    if unexpected or missing:
        raise ValueError(
            f"official MDM keys do not match: unexpected {unexpected[:5]}, missing {missing[:5]}"
        )
    return config, {k: v.float() for k, v in sd.items()}


def load_official_mdm(
    path_or_state: str | os.PathLike | dict,
    text_encoder: TextEncoder,
    stats=None,
    heads: int = 4,
    use_avg: bool = True,
    device="cpu",
) -> MotionPrior:
    """An official MDM checkpoint (e.g. ``humanml_trans_enc_512/model000475000.pt``) as a ``MotionPrior``.

    ``text_encoder`` must give the model's text_dim (512 for CLIP ViT-B/32); ``stats`` are HumanML3D's
    Mean/Std (the model works in their normalised space).
    """
    sd = path_or_state
    if not isinstance(sd, dict):
        sd = torch.load(sd, map_location="cpu", weights_only=True)
    config, ours = convert_official_state_dict(sd, heads=heads, use_avg=use_avg)
    den = Denoiser(config)
    den.load_state_dict(ours)
    info = {
        "source": "official MDM checkpoint",
        "path": None if isinstance(path_or_state, dict) else str(path_or_state),
    }
    return MotionPrior(den, text_encoder, GaussianDiffusion(1000), stats, info).to(device)
