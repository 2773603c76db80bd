"""MDM-structured x0 denoiser (Tevet et al. 2023; spec MDM-HUMANML3D-REFERENCE §2.1-2.3).

Module names follow MDM (`input_process.poseEmbedding`, `embed_timestep.time_embed`, `embed_text`,
`seqTransEncoder`, `output_process.poseFinal`) so the official state dict maps one to one; the two
sinusoidal tables are non-persistent buffers (the official loader deletes them anyway).
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

__all__ = [
    "DenoiserConfig", "Denoiser", "OFFICIAL_MDM_CONFIG", "build_denoiser", "sinusoidal_table", "cfg_x0"
]



@contextmanager
def _mha_fastpath(enabled: bool):
    """Switch PyTorch's fused inference path of the transformer layers for one call, then restore it.

    Its ``_masked_softmax`` for a key-padding mask is slow on CPU: 48 % of a 32 x 196 forward pass,
    which runs 1.7x faster (810 -> 460 ms, 1 thread, same outputs to 2e-6) on the standard path,
    whose attention is ``scaled_dot_product_attention``. Training and grad calls never take it."""
    prev = torch.backends.mha.get_fastpath_enabled()
    torch.backends.mha.set_fastpath_enabled(enabled)
    try:
        yield
    finally:
        torch.backends.mha.set_fastpath_enabled(prev)

@dataclass
class DenoiserConfig:
    nfeats: int = 263
    latent_dim: int = 256
    layers: int = 4
    heads: int = 4
    ff_size: int = 1024
    dropout: float = 0.1
    text_dim: int = 384
    cond_mask_prob: float = 0.1
    # Key-padding mask over padded frames (MDM's newer `--mask_frames`): padding cannot leak into the
    # valid frames, so a motion's sample does not depend on how far its batch is padded. The 2022
    # official model was trained without it (OFFICIAL_MDM_CONFIG turns it off).
    mask_frames: bool = True
    max_len: int = 5000
    # Output parameterisation. "x0": the head's output IS x̂0 (MDM). "skip": x̂0 = √ᾱ_t·x_t + √(1−ᾱ_t)·head
    # (the Wiener denoiser of unit-variance data plus a learned correction, EDM-style c_skip/c_out
    # preconditioning for the cosine VP schedule). Both predict x0 = E[x0|x_t]; "skip" is precise at low
    # noise from the first step, which a short CPU training run otherwise never reaches.
    parameterization: str = "x0"
    # Kernel of two zero-initialised residual depthwise temporal convolutions (after the input
    # embedding and before the output head); 0 = off (MDM). A local smoothing bias that a transformer
    # with sinusoidal positions learns only slowly; zero init keeps a warm-started model's function.
    temporal_conv: int = 0
    # Frames per transformer token (1 = MDM). With p > 1 the input Linear takes p consecutive frames
    # (263·p) and the output Linear gives them back: p times fewer tokens, so a wider network at the
    # same cost. Padded frames are zeroed before patching, so padding still cannot leak.
    patch: int = 1
    # "transformer" (MDM, this module) or "unet" (mic_sim/prior/unet.py: 1-D conv U-Net over time);
    # the unet_* fields are read by the U-Net only.
    arch: str = "transformer"
    unet_channels: tuple[int, ...] = (128, 192, 256)
    unet_blocks: int = 2
    unet_kernel: int = 5
    unet_attn_layers: int = 2
    # U-Net only, with "skip": kernel of a direct per-channel temporal filter of x_t into x̂0 whose
    # output is divided by √(1−ᾱ_t) (floored at 0.02) before the head's √(1−ᾱ_t) multiplies it back, so the
    # filter acts on x̂0 with the same weights at every t (gain 1 + Linear(t)). The optimal denoiser at low
    # noise removes the noise's high-frequency part, a t-independent high-pass of x_t; through the head's
    # √(1−ᾱ_t) it needs weights of up to 50x, which run 11 never learned (identity for t <= 20). 0 = off.
    xt_highpass: int = 0
    # U-Net only, with "skip": a per-frame linear map of x_t across its 263 channels into x̂0, scaled like
    # xt_highpass (same weights at every t, gain 1 + Linear(t)). ric, rot6d and the local velocities encode
    # one pose, so noise that breaks their agreement is removable even where a per-channel filter cannot
    # beat the identity (reports/prior_bakeoff/README.md §5). False = off.
    xt_mix: bool = False

    def __post_init__(self):
        if self.arch not in ("transformer", "unet"):
            raise ValueError(f"arch must be 'transformer' or 'unet', got {self.arch!r}")
        self.unet_channels = tuple(int(c) for c in self.unet_channels)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["unet_channels"] = list(self.unet_channels)  # JSON-friendly, and equal after a round trip
        return d

    @classmethod
    def from_dict(cls, d: dict) -> DenoiserConfig:
        known = set(cls.__dataclass_fields__)
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown DenoiserConfig keys: {sorted(unknown)}")
        return cls(**d)


OFFICIAL_MDM_CONFIG = DenoiserConfig(
    latent_dim=512,
    layers=8,
    heads=4,
    ff_size=1024,
    dropout=0.1,
    text_dim=512,
    cond_mask_prob=0.1,
    mask_frames=False,
)


def zero_init(*modules: nn.Module) -> None:
    """Zero the weight and bias of each module (a residual branch or head that starts switched off)."""
    for mod in modules:
        nn.init.zeros_(mod.weight)
        nn.init.zeros_(mod.bias)


def register_skip_buffers(module: nn.Module) -> None:
    """√ᾱ_t and √(1−ᾱ_t) of the 1000-step cosine schedule as non-persistent buffers (the "skip"
    parameterisation: x̂0 = √ᾱ_t·x_t + √(1−ᾱ_t)·head)."""
    from .diffusion import cosine_betas

    ab = torch.as_tensor(np.cumprod(1.0 - cosine_betas(1000)), dtype=torch.float32)
    module.register_buffer("_sqrt_ab", ab.sqrt(), persistent=False)
    module.register_buffer("_sqrt_1mab", (1.0 - ab).sqrt(), persistent=False)


def checked_inputs(cfg: DenoiserConfig, x_t: torch.Tensor, t, text_emb, cond_mask):
    """The checks and defaults every denoiser's ``forward`` shares: ``x_t (B, F, nfeats)``, ``t`` a
    scalar or ``(B,)`` (returned as long ``(B,)``), ``text_emb (B, text_dim)`` (zeros when None: the
    null condition) multiplied by ``cond_mask`` (B,) when given. Returns ``(t, text_emb)``."""
    if x_t.ndim != 3 or x_t.shape[-1] != cfg.nfeats:
        raise ValueError(f"x_t must be (B, F, {cfg.nfeats}), got {tuple(x_t.shape)}")
    b = x_t.shape[0]
    t = torch.as_tensor(t, device=x_t.device).long()
    t = t.expand(b) if t.ndim == 0 else t
    if t.shape != (b,):
        raise ValueError(f"t must be a scalar or ({b},), got {tuple(t.shape)}")
    if text_emb is None:
        text_emb = torch.zeros(b, cfg.text_dim, device=x_t.device, dtype=x_t.dtype)
    if text_emb.shape != (b, cfg.text_dim):
        raise ValueError(f"text_emb must be ({b}, {cfg.text_dim}), got {tuple(text_emb.shape)}")
    text_emb = text_emb.to(x_t.dtype)
    if cond_mask is not None:
        text_emb = text_emb * cond_mask.to(device=x_t.device, dtype=x_t.dtype)[:, None]
    return t, text_emb


def sinusoidal_table(max_len: int, d: int) -> torch.Tensor:
    """pe[pos, 2i] = sin(pos·10000^(−2i/d)), pe[pos, 2i+1] = cos(…), shape (max_len, d)."""
    pos = torch.arange(max_len, dtype=torch.float32)[:, None]
    div = torch.exp(torch.arange(0, d, 2, dtype=torch.float32) * (-math.log(10000.0) / d))
    pe = torch.zeros(max_len, d)
    pe[:, 0::2] = torch.sin(pos * div)
    pe[:, 1::2] = torch.cos(pos * div)
    return pe


class _PositionalEncoding(nn.Module):
    def __init__(self, d: int, dropout: float, max_len: int):
        super().__init__()
        self.dropout = nn.Dropout(dropout)
        self.register_buffer("pe", sinusoidal_table(max_len, d), persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # x (B, S, d)
        return self.dropout(x + self.pe[None, : x.shape[1]])


class _TimestepEmbedder(nn.Module):
    def __init__(self, d: int, pos_encoder: _PositionalEncoding):
        super().__init__()
        self.time_embed = nn.Sequential(nn.Linear(d, d), nn.SiLU(), nn.Linear(d, d))
        # Shares MDM's table; kept outside the module tree so it is not registered twice.
        self._pos = [pos_encoder]

    def forward(self, t: torch.Tensor) -> torch.Tensor:  # (B,) -> (B, d)
        return self.time_embed(self._pos[0].pe[t])


class _InputProcess(nn.Module):
    def __init__(self, nfeats: int, d: int):
        super().__init__()
        self.poseEmbedding = nn.Linear(nfeats, d)

    def forward(self, x):
        return self.poseEmbedding(x)


class _OutputProcess(nn.Module):
    def __init__(self, d: int, nfeats: int):
        super().__init__()
        self.poseFinal = nn.Linear(d, nfeats)

    def forward(self, h):
        return self.poseFinal(h)


class Denoiser(nn.Module):
    """x0 predictor: ``forward(x_t (B,F,263) features_norm, t (B,), text_emb (B,D), cond_mask (B,))``.

    One conditioning token = time_embed(pe[t]) + embed_text(text_emb · keep) is prepended to the
    embedded frames; post-norm GELU TransformerEncoder; the token's output is dropped. The null
    condition is the zero vector *before* ``embed_text`` (MDM ``mask_cond``).
    """

    def __init__(self, config: DenoiserConfig | None = None):
        super().__init__()
        self.config = cfg = config or DenoiserConfig()
        if cfg.arch != "transformer":
            raise ValueError(f"Denoiser is the transformer; build arch {cfg.arch!r} with build_denoiser")
        if cfg.latent_dim % cfg.heads:
            raise ValueError(f"latent_dim {cfg.latent_dim} not divisible by heads {cfg.heads}")
        if cfg.latent_dim % 2:
            raise ValueError("latent_dim must be even (sinusoidal table)")
        d = cfg.latent_dim
        if cfg.patch < 1:
            raise ValueError(f"patch must be >= 1, got {cfg.patch}")
        self.input_process = _InputProcess(cfg.nfeats * cfg.patch, d)
        self.sequence_pos_encoder = _PositionalEncoding(d, cfg.dropout, cfg.max_len)
        self.embed_timestep = _TimestepEmbedder(d, self.sequence_pos_encoder)
        self.embed_text = nn.Linear(cfg.text_dim, d)
        layer = nn.TransformerEncoderLayer(
            d, cfg.heads, cfg.ff_size, cfg.dropout, activation="gelu", batch_first=True, norm_first=False
        )
        self.seqTransEncoder = nn.TransformerEncoder(layer, cfg.layers, enable_nested_tensor=False)
        self.output_process = _OutputProcess(d, cfg.nfeats * cfg.patch)
        if cfg.parameterization not in ("x0", "skip"):
            raise ValueError(f"parameterization must be 'x0' or 'skip', got {cfg.parameterization!r}")
        if cfg.temporal_conv:
            k = cfg.temporal_conv
            if k < 0 or k % 2 == 0:
                raise ValueError(f"temporal_conv must be 0 or an odd kernel size, got {k}")
            self.temporal_in = nn.Conv1d(d, d, k, padding=k // 2, groups=d)
            self.temporal_out = nn.Conv1d(d, d, k, padding=k // 2, groups=d)
            zero_init(self.temporal_in, self.temporal_out)
            if cfg.parameterization == "skip":
                # Direct per-channel temporal filter of x_t into the correction head, with a gain per
                # channel from the timestep embedding: lets the head cancel per-frame noise in all
                # 263 channels, which the d-wide embedding (d < 263) cannot carry. Zero init.
                self.skip_filter = nn.Conv1d(cfg.nfeats, cfg.nfeats, k, padding=k // 2, groups=cfg.nfeats)
                self.skip_gain = nn.Linear(d, cfg.nfeats)
                zero_init(self.skip_filter, self.skip_gain)
        register_skip_buffers(self)

    def forward(
        self,
        x_t: torch.Tensor,
        t: torch.Tensor,
        text_emb: torch.Tensor | None = None,
        cond_mask: torch.Tensor | None = None,
        lengths: torch.Tensor | None = None,
    ) -> torch.Tensor:
        cfg = self.config
        t, text_emb = checked_inputs(cfg, x_t, t, text_emb, cond_mask)
        b, f, _ = x_t.shape
        p = cfg.patch
        n_tok = -(-f // p)
        if n_tok + 1 > cfg.max_len:
            raise ValueError(f"{f} frames exceed max_len {cfg.max_len - 1}")
        emb = self.embed_timestep(t)
        t_emb = emb
        emb = emb + self.embed_text(text_emb)
        pad = valid = frame_valid = None
        if cfg.mask_frames and lengths is not None:
            lengths = torch.as_tensor(lengths, device=x_t.device)
            frame_valid = torch.arange(f, device=x_t.device)[None] < lengths[:, None]
            valid = torch.arange(n_tok, device=x_t.device)[None] * p < lengths[:, None]  # per token
            pad = torch.cat([torch.zeros(b, 1, dtype=torch.bool, device=x_t.device), ~valid], dim=1)
        if p == 1:
            hx = self.input_process(x_t)
        else:
            xp = x_t if frame_valid is None else x_t * frame_valid[..., None].to(x_t.dtype)
            xp = torch.nn.functional.pad(xp, (0, 0, 0, n_tok * p - f))
            hx = self.input_process(xp.reshape(b, n_tok, p * cfg.nfeats))
        if cfg.temporal_conv:
            hx = hx + self._tconv(self.temporal_in, hx, valid)
        h = torch.cat([emb[:, None], hx], dim=1)
        h = self.sequence_pos_encoder(h)
        with _mha_fastpath(False):
            h = self.seqTransEncoder(h, src_key_padding_mask=pad)[:, 1:]
        if cfg.temporal_conv:
            h = h + self._tconv(self.temporal_out, h, valid)
        out = self.output_process(h)
        if p > 1:
            out = out.reshape(b, n_tok * p, cfg.nfeats)[:, :f]
        if cfg.temporal_conv and cfg.parameterization == "skip":
            gain = 1.0 + self.skip_gain(t_emb)[:, None, :]
            out = out + gain * self._tconv(self.skip_filter, x_t, frame_valid)
        if cfg.parameterization == "skip":
            out = self._sqrt_ab[t][:, None, None] * x_t + self._sqrt_1mab[t][:, None, None] * out
        return out

    @staticmethod
    def _tconv(conv: nn.Conv1d, h: torch.Tensor, valid: torch.Tensor | None) -> torch.Tensor:
        # padded frames are zeroed first so that they cannot leak into valid frames
        if valid is not None:
            h = h * valid[..., None].to(h.dtype)
        return conv(h.transpose(1, 2)).transpose(1, 2)


def build_denoiser(config: DenoiserConfig | None = None) -> nn.Module:
    """The denoiser ``config.arch`` names: :class:`Denoiser` (transformer) or the 1-D conv U-Net."""
    config = config or DenoiserConfig()
    if config.arch == "unet":
        from .unet import UNetDenoiser

        return UNetDenoiser(config)
    return Denoiser(config)


def cfg_x0(
    denoiser: Denoiser,
    x_t: torch.Tensor,
    t: torch.Tensor,
    text_emb: torch.Tensor,
    guidance: float | torch.Tensor = 2.5,
    lengths: torch.Tensor | None = None,
) -> torch.Tensor:
    """Classifier-free guidance on x0 (MDM `cfg_sampler.py`): x0_u + s · (x0_c − x0_u).

    Conditional and unconditional passes run as ONE batched call; ``guidance`` is a float or (B,).
    s = 1 runs only the conditional pass.
    """
    b = x_t.shape[0]
    if isinstance(guidance, (int, float)) and float(guidance) == 1.0:
        keep = torch.ones(b, dtype=torch.bool, device=x_t.device)
        return denoiser(x_t, t, text_emb, keep, lengths)
    keep = torch.cat([torch.ones(b, dtype=torch.bool), torch.zeros(b, dtype=torch.bool)]).to(x_t.device)
    l2 = None if lengths is None else torch.cat([lengths, lengths])
    out = denoiser(torch.cat([x_t, x_t]), torch.cat([t, t]), torch.cat([text_emb, text_emb]), keep, l2)
    x0_c, x0_u = out[:b], out[b:]
    s = torch.as_tensor(guidance, dtype=x_t.dtype, device=x_t.device)
    if s.ndim == 1:
        s = s[:, None, None]
    return x0_u + s * (x0_c - x0_u)
