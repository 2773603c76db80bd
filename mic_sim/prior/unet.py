"""A 1-D convolutional U-Net x0 denoiser over time (GMD's TemporalUnet idea, our own small version).

Why a second denoiser: the MDM-structured transformer, trained for the ~10k steps two CPU cores
allow, never learned a gait. Its walking samples had no step rhythm at all (toes in planted contact
in 8-21 % of frames against 97 % in real walking; docs/ARCHITECTURE.md, "The prior"). Convolutions
over time see the neighbouring frames from the first step, and a foot contact or a step cycle is
local temporal structure, which is what they learn first (spec PRIOR-DESIGN-REFERENCE §2, §5).

Shape of the network (``DenoiserConfig(arch="unet")``):

* input: Conv1d(263 -> C0, k) over the masked x_t;
* encoder: per level ``unet_blocks`` residual blocks (conv k -> per-frame GroupNorm -> FiLM from
  the condition -> Mish -> dropout -> zero-initialised conv k), then a stride-2 conv down;
* bottleneck: ``unet_attn_layers`` post-norm transformer layers (sinusoidal positions of the original
  frame index, key-padding mask) for the global structure of the motion (where it turns, when it stops);
* decoder: nearest-neighbour x2, conv 3, concatenated skip, residual blocks;
* output: per-frame GroupNorm -> Mish -> zero-initialised Conv1d(C0 -> 263, 1), plus (with
  ``temporal_conv`` k and the "skip" parameterisation) a per-channel temporal filter of x_t whose
  gain per channel is a function of t, as in the transformer.

The condition is one vector per motion: time_embed(sinusoid(t)) + embed_text(text_emb * keep), as in
MDM's conditioning token, given to every block by FiLM (AdaGN, GMD). Normalisation is per frame
(over channel groups, not over time) and every conv sees zeros past a motion's length, so a motion's
output does not depend on how far its batch is padded (tested). With ``parameterization="skip"`` the
output is x̂0 = √ᾱ_t·x_t + √(1−ᾱ_t)·net, and the zero-initialised head makes the untrained network the
Wiener denoiser of unit-variance data.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from .denoiser import _mha_fastpath, checked_inputs, register_skip_buffers, sinusoidal_table, zero_init

__all__ = ["UNetDenoiser"]


class _FrameGroupNorm(nn.GroupNorm):
    """GroupNorm over channel groups at each frame separately: (B, T, C) in, no statistics over time."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, t, c = x.shape  # (B, T, C): the network's layout (see _conv)
        y = F.group_norm(x.reshape(b * t, c), self.num_groups, self.weight, self.bias, self.eps)
        return y.reshape(b, t, c)


def _groups(c: int) -> int:
    for g in (8, 4, 2):
        if c % g == 0:
            return g
    return 1


def _conv(h: torch.Tensor, conv: nn.Conv1d) -> torch.Tensor:
    """``conv`` over time of ``h (B, T, C)``, returning ``(B, T', C')``.

    The network keeps activations as (B, T, C): a per-frame GroupNorm is then a free reshape (no
    transposed copies), and the view (B, C, 1, T) of such a tensor is channels-last, which oneDNN's
    convolutions take without a reorder. The whole forward is 1.2x faster than the (B, C, T) Conv1d one
    at 32 x 196 frames on one thread (``benchmarks/bench_unet_layout.py``), with the same weights.
    """
    w = conv.weight.unsqueeze(2)
    y = F.conv2d(h.transpose(1, 2).unsqueeze(2), w, conv.bias, stride=(1, conv.stride[0]),
                 padding=(0, conv.padding[0]), groups=conv.groups)
    return y.squeeze(2).transpose(1, 2)


class _ResBlock(nn.Module):
    def __init__(self, cin: int, cout: int, cond_dim: int, kernel: int, dropout: float):
        super().__init__()
        self.conv1 = nn.Conv1d(cin, cout, kernel, padding=kernel // 2)
        self.norm1 = _FrameGroupNorm(_groups(cout), cout)
        self.film = nn.Linear(cond_dim, 2 * cout)
        self.drop = nn.Dropout(dropout)
        self.conv2 = nn.Conv1d(cout, cout, kernel, padding=kernel // 2)
        self.skip = nn.Conv1d(cin, cout, 1) if cin != cout else nn.Identity()
        zero_init(self.film, self.conv2)  # FiLM starts at scale 1 / shift 0; the block at identity

    def forward(self, h: torch.Tensor, cond: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """``h (B, T, C)``, ``cond (B, D)``, ``mask (B, T, 1)``."""
        y = self.norm1(_conv(h * mask, self.conv1))
        scale, shift = self.film(cond)[:, None, :].chunk(2, dim=2)
        y = self.drop(F.mish(y * (1.0 + scale) + shift))
        skip = h if isinstance(self.skip, nn.Identity) else _conv(h, self.skip)
        return skip + _conv(y * mask, self.conv2)


class UNetDenoiser(nn.Module):
    """``forward(x_t (B,F,263), t (B,), text_emb (B,D), cond_mask (B,), lengths (B,))`` -> x̂0 (B,F,263).

    Same call signature and conditioning rules as :class:`~mic_sim.prior.denoiser.Denoiser`.
    """

    def __init__(self, config):
        super().__init__()
        self.config = cfg = config
        chans = [int(c) for c in cfg.unet_channels]
        if len(chans) < 1 or min(chans) < 1:
            raise ValueError(f"unet_channels must be positive, got {cfg.unet_channels}")
        k = int(cfg.unet_kernel)
        if k < 1 or k % 2 == 0:
            raise ValueError(f"unet_kernel must be odd, got {k}")
        if cfg.parameterization not in ("x0", "skip"):
            raise ValueError(f"parameterization must be 'x0' or 'skip', got {cfg.parameterization!r}")
        d = cfg.latent_dim
        if d % 2:
            raise ValueError("latent_dim must be even (sinusoidal timestep table)")

        self.register_buffer("t_table", sinusoidal_table(1000, d), persistent=False)
        self.time_embed = nn.Sequential(nn.Linear(d, d), nn.SiLU(), nn.Linear(d, d))
        self.embed_text = nn.Linear(cfg.text_dim, d)
        self.cond_act = nn.SiLU()
        self.input_conv = nn.Conv1d(cfg.nfeats, chans[0], k, padding=k // 2)
        nb = int(cfg.unet_blocks)
        self.down_blocks = nn.ModuleList()
        self.downsample = nn.ModuleList()
        for lvl, c in enumerate(chans):
            cin = chans[lvl - 1] if lvl else chans[0]
            self.down_blocks.append(
                nn.ModuleList([_ResBlock(cin if b == 0 else c, c, d, k, cfg.dropout) for b in range(nb)])
            )
            if lvl < len(chans) - 1:
                self.downsample.append(nn.Conv1d(c, c, 3, stride=2, padding=1))
        bottom = chans[-1]
        self.attn = None
        if cfg.unet_attn_layers:
            if bottom % cfg.heads:
                raise ValueError(f"bottom channels {bottom} not divisible by heads {cfg.heads}")
            layer = nn.TransformerEncoderLayer(
                bottom, cfg.heads, 2 * bottom, cfg.dropout, activation="gelu", batch_first=True
            )
            self.attn = nn.TransformerEncoder(layer, cfg.unet_attn_layers, enable_nested_tensor=False)
            self.register_buffer("pos_table", sinusoidal_table(cfg.max_len, bottom), persistent=False)
        self.upsample = nn.ModuleList()
        self.up_blocks = nn.ModuleList()
        for lvl in range(len(chans) - 2, -1, -1):
            c, below = chans[lvl], chans[lvl + 1]
            self.upsample.append(nn.Conv1d(below, c, 3, padding=1))
            self.up_blocks.append(
                nn.ModuleList([_ResBlock(2 * c if b == 0 else c, c, d, k, cfg.dropout) for b in range(nb)])
            )
        self.out_norm = _FrameGroupNorm(_groups(chans[0]), chans[0])
        self.out_conv = nn.Conv1d(chans[0], cfg.nfeats, 1)
        zero_init(self.out_conv)
        self.skip_filter = self.skip_gain = None
        if cfg.parameterization == "skip" and cfg.temporal_conv:
            # A direct per-channel temporal filter of x_t into the head, its gain per channel set by
            # the timestep (as the transformer's): at low noise the head must output the noise
            # itself, amplified by 1/√(1−ᾱ_t) (up to 40x), which a path through normalised features
            # learns slowly; without it the U-Net stayed the identity for t <= 300 after 560 steps.
            kf = int(cfg.temporal_conv)
            self.skip_filter = nn.Conv1d(cfg.nfeats, cfg.nfeats, kf, padding=kf // 2, groups=cfg.nfeats)
            self.skip_gain = nn.Linear(d, cfg.nfeats)
            zero_init(self.skip_filter, self.skip_gain)
        self.hp_filter = self.hp_gain = None
        if cfg.parameterization == "skip" and cfg.xt_highpass:
            kh = int(cfg.xt_highpass)
            if kh % 2 == 0:
                raise ValueError(f"xt_highpass must be 0 or an odd kernel size, got {kh}")
            self.hp_filter = nn.Conv1d(cfg.nfeats, cfg.nfeats, kh, padding=kh // 2, groups=cfg.nfeats)
            self.hp_gain = nn.Linear(d, cfg.nfeats)
            zero_init(self.hp_filter, self.hp_gain)
        self.mix = self.mix_gain = None
        if cfg.parameterization == "skip" and cfg.xt_mix:
            self.mix = nn.Linear(cfg.nfeats, cfg.nfeats)
            self.mix_gain = nn.Linear(d, cfg.nfeats)
            zero_init(self.mix, self.mix_gain)
        register_skip_buffers(self)
        self.levels = len(chans)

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
        if f > cfg.max_len:
            raise ValueError(f"{f} frames exceed max_len {cfg.max_len}")
        t_emb = self.time_embed(self.t_table[t])
        cond = self.cond_act(t_emb + self.embed_text(text_emb))

        if cfg.mask_frames and lengths is not None:
            lengths = torch.as_tensor(lengths, device=x_t.device)
            valid = torch.arange(f, device=x_t.device)[None] < lengths[:, None]
        else:
            valid = torch.ones(b, f, dtype=torch.bool, device=x_t.device)
        # activations are (B, T, C) throughout (see _conv); masks (B, T, 1) per level
        masks = [valid[:, :, None].to(x_t.dtype)]
        for _ in range(self.levels - 1):
            masks.append(masks[-1][:, ::2])

        xm = x_t * masks[0]
        h = _conv(xm, self.input_conv)
        skips = []
        for lvl in range(self.levels):
            for block in self.down_blocks[lvl]:
                h = block(h, cond, masks[lvl])
            if lvl < self.levels - 1:
                skips.append(h)
                h = _conv(h * masks[lvl], self.downsample[lvl])
        if self.attn is not None:
            stride = 2 ** (self.levels - 1)
            pos = self.pos_table[torch.arange(h.shape[1], device=h.device) * stride]
            pad = ~(masks[-1][:, :, 0] > 0)
            with _mha_fastpath(False):
                h = self.attn(h + pos[None], src_key_padding_mask=pad) * masks[-1]
        for k, lvl in enumerate(range(self.levels - 2, -1, -1)):
            skip = skips[lvl]
            # masked again at the finer rate: nearest-neighbour copies the last valid coarse frame
            # one fine frame past the motion's end, where an unpadded motion has the conv's zeros
            h = h.repeat_interleave(2, dim=1)[:, : skip.shape[1]] * masks[lvl]
            h = torch.cat([_conv(h, self.upsample[k]), skip], dim=2)
            for block in self.up_blocks[k]:
                h = block(h, cond, masks[lvl])
        out = F.linear(F.mish(self.out_norm(h)) * masks[0], self.out_conv.weight[:, :, 0], self.out_conv.bias)
        if self.skip_filter is not None:
            gain = 1.0 + self.skip_gain(t_emb)[:, None, :]
            out = out + gain * _conv(xm, self.skip_filter)
        # xt_highpass / xt_mix: divided by sqrt(1 - ab) so they act on x0 with the same weights at every t
        inv_sigma = 1.0 / self._sqrt_1mab[t].clamp_min(0.02)[:, None, None]
        if self.hp_filter is not None:
            out = out + (1.0 + self.hp_gain(t_emb)[:, None, :]) * inv_sigma * _conv(xm, self.hp_filter)
        if self.mix is not None:
            out = out + (1.0 + self.mix_gain(t_emb)[:, None, :]) * inv_sigma * self.mix(xm)
        if cfg.parameterization == "skip":
            out = self._sqrt_ab[t][:, None, None] * x_t + self._sqrt_1mab[t][:, None, None] * out
        return out


def unet_receptive_field(config) -> int:
    """Frames on either side that one output frame sees through the convolutions alone (no attention)."""
    k, nb, levels = int(config.unet_kernel), int(config.unet_blocks), len(config.unet_channels)
    half = k // 2
    rf = half  # input conv
    for lvl in range(levels):
        rf += 2 * nb * half * 2**lvl
        if lvl < levels - 1:
            rf += 2**lvl  # stride-2 conv 3
    for lvl in range(levels - 2, -1, -1):
        rf += 2**lvl + 2 * nb * half * 2**lvl
    return rf
