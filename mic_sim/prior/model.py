"""``MotionPrior``: denoiser + text encoder + diffusion + feature stats, with save/load and sampling."""

from __future__ import annotations

import json
import os
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from mic_sim.errors import UserError

from .denoiser import Denoiser, DenoiserConfig, build_denoiser, cfg_x0
from .diffusion import GaussianDiffusion
from .sampler import SPACINGS, DDIMScheduler, sample_loop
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
# Our priors sample with trailing timesteps: MDM's leading respacing starts 10-step DDIM at t = 900 with
# pure noise, and their 10-step walks were 3x slower than their 50-step ones (sampler.space_timesteps).
DEFAULT_SPACING = "trailing"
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
        spacing: str | None = None,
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
        # DDIM timestep spacing of every sampler built on this prior (``sampler.space_timesteps``):
        # "trailing" for ours, "leading" (MDM's respacing) for the official MDM stack
        self.spacing = spacing or self.info.get("spacing") or DEFAULT_SPACING
        if self.spacing not in SPACINGS:
            raise ValueError(f"spacing must be one of {SPACINGS}, got {self.spacing!r}")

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
    def scheduler(self, steps: int | str = 50, eta: float = 0.0, spacing: str | None = None) -> DDIMScheduler:
        """The DDIM scheduler of this prior (``spacing`` None: the prior's, ``self.spacing``)."""
        return DDIMScheduler(self.diffusion, steps, eta, spacing or self.spacing)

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
        spacing: str | None = None,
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
        sched = self.scheduler(steps, eta, spacing)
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
    """Load a prior (default: ``$MIC_SIM_PRIOR`` or the shipped checkpoint).

    ``official:CKPT,stats=HML_DIR,...`` names the official MDM stack (``mic_sim.prior.official``)."""
    spec = path if path is not None else os.environ.get("MIC_SIM_PRIOR")
    if spec is not None and os.fspath(spec).startswith("official:"):
        from .official import resolve_prior

        return resolve_prior(os.fspath(spec), device=device, text_encoder=text_encoder)
    return MotionPrior.load(path if path is not None else default_checkpoint_path(), device, text_encoder)


# -- the official MDM checkpoint ------------------------------------------------------------------
_OFFICIAL_LAYER = re.compile(r"seqTransEncoder\.layers\.(\d+)\.")
# MDM's get_model_args passes num_heads=4 to every model it builds; its parsers have no heads option, so
# args.json never holds one (spec §2.1 / §2.5). A fork that changed it may write "heads" / "num_heads".
MDM_HEADS = 4


def read_official_args(checkpoint_path) -> dict | None:
    """``args.json`` beside an MDM checkpoint (MDM's train_mdm.py writes it to the save dir), or None."""
    if checkpoint_path is None:
        return None
    p = Path(checkpoint_path).parent / "args.json"
    if not p.is_file():
        return None
    try:
        args = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as err:
        raise UserError(f"{p}: not readable as JSON ({err})") from None
    if not isinstance(args, dict):
        raise UserError(f"{p}: expected a JSON object of MDM's arguments")
    return args


def _check_official_args(args: dict, d: int, layers: int, nfeats: int) -> None:
    """What args.json says must be what the state dict is and what our Denoiser can be."""
    if args.get("arch", "trans_enc") != "trans_enc":
        raise UserError(f"args.json: arch {args['arch']!r}; only MDM's 'trans_enc' maps onto our Denoiser")
    if args.get("text_encoder_type", "clip") != "clip":
        raise UserError(f"args.json: text_encoder_type {args['text_encoder_type']!r}; only CLIP is wired")
    if args.get("emb_policy", "add") != "add":
        raise UserError(f"args.json: emb_policy {args['emb_policy']!r}; only 'add' is implemented")
    if args.get("context_len", 0) or args.get("pred_len", 0):
        raise UserError("args.json: context_len / pred_len set (DiP, autoregressive); not supported")
    if args.get("multi_target_cond") or args.get("lambda_target_loc", 0):
        raise UserError("args.json: target-location conditioning is not supported")
    if args.get("dataset", "humanml") not in ("humanml",) or nfeats != 263:
        raise UserError(f"args.json: dataset {args.get('dataset')!r} ({nfeats} features); only HumanML3D")
    if args.get("noise_schedule", "cosine") != "cosine":
        raise UserError(f"args.json: noise_schedule {args['noise_schedule']!r}; only 'cosine' is implemented")
    for key, have in (("latent_dim", d), ("layers", layers)):
        if key in args and int(args[key]) != have:
            raise UserError(f"args.json says {key} = {args[key]}, the checkpoint's weights have {have}: "
                            "this args.json does not belong to this checkpoint")


def official_heads(heads: int | None, args: dict | None, latent_dim: int) -> tuple[int, str]:
    """(heads, where that number comes from). The state dict does not store it (the in-projection is
    (3d, d) for any head count), so it is taken from ``heads``, from args.json, or MDM's fixed 4;
    a given ``heads`` that contradicts args.json, or that does not divide latent_dim, is an error."""
    saved = None
    if args is not None:
        for key in ("heads", "num_heads", "n_heads"):
            if key in args:
                saved = (int(args[key]), f"args.json '{key}'")
                break
    if heads is not None:
        heads = int(heads)
        if saved is not None and saved[0] != heads:
            raise UserError(f"heads = {heads} given, but {saved[1]} says {saved[0]}: a wrong head count "
                            "loads without error and gives wrong outputs")
        src = "given" + (f" (agrees with {saved[1]})" if saved else "")
        if saved is None and args is not None and heads != MDM_HEADS:
            import warnings

            warnings.warn(f"heads = {heads} given for a checkpoint whose args.json has no head count: MDM's "
                          f"own code always builds {MDM_HEADS} heads", stacklevel=3)
            src += f"; MDM's own code always uses {MDM_HEADS}"
    elif saved is not None:
        heads, src = saved[0], saved[1]
    elif args is not None:
        heads = MDM_HEADS
        src = f"MDM's fixed num_heads = {MDM_HEADS} (args.json beside the checkpoint has no head count)"
    else:
        heads = MDM_HEADS
        src = (f"assumed: MDM's fixed num_heads = {MDM_HEADS}; not stored in the state dict and no "
               "args.json beside the checkpoint")
    if heads < 1 or latent_dim % heads:
        raise UserError(f"heads = {heads} does not divide the checkpoint's latent_dim {latent_dim}")
    return heads, src


def official_mask_frames(args: dict | None) -> tuple[bool, str]:
    """(mask_frames, where that comes from): args.json's ``mask_frames`` when it has one; an args.json
    without the key predates the option (False); without args.json, the 2022 release's False."""
    if args is not None and "mask_frames" in args:
        return bool(args["mask_frames"]), "args.json 'mask_frames'"
    if args is not None:
        return False, "args.json has no 'mask_frames' (it predates MDM's --mask_frames): off"
    return False, ("assumed off: the 2022 release (humanml_trans_enc_512) was trained without frame masking; "
                   "no args.json beside the checkpoint to say otherwise")


def convert_official_state_dict(
    sd: dict, heads: int | None = None, use_avg: bool = True, args: dict | None = None
) -> tuple[DenoiserConfig, dict]:
    """Map an official MDM state dict (spec §2.4) to ``(DenoiserConfig, our state dict)``.

    Accepts the flat dict or the EMA wrapper ``{'model', 'model_avg'}`` (``model_avg`` preferred when
    ``use_avg``); drops ``clip_model.*`` and the two ``.pe`` buffers; every other key must map.
    ``heads`` is not recoverable from the shapes: see :func:`official_heads` (default MDM's 4);
    ``args`` (MDM's args.json) sets mask_frames, cond_mask_prob and pos_embed_max_len and is checked
    against the weights (see :func:`_check_official_args`).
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
    if args is not None:
        _check_official_args(args, int(d), layers, int(nfeats))
    heads, _ = official_heads(heads, args, int(d))
    mask_frames, _ = official_mask_frames(args)
    config = DenoiserConfig(
        nfeats=int(nfeats),
        latent_dim=int(d),
        layers=layers,
        heads=heads,
        ff_size=int(ff),
        dropout=0.1,
        text_dim=int(text_dim),
        cond_mask_prob=float((args or {}).get("cond_mask_prob", 0.1)),
        mask_frames=mask_frames,
        max_len=int((args or {}).get("pos_embed_max_len", 5000)),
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


def read_official_checkpoint(path) -> dict:
    """``torch.load`` of an MDM checkpoint, tensors only (``weights_only``)."""
    from mic_sim.errors import readable_file

    readable_file(path, "MDM checkpoint")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - one line for the user, whatever torch raised
        raise UserError(f"{path}: not loadable as a tensors-only checkpoint "
                        f"({type(err).__name__}: {str(err).splitlines()[0][:200]})") from None


def load_official_mdm(
    path_or_state: str | os.PathLike | dict,
    text_encoder: TextEncoder,
    stats=None,
    heads: int | None = None,
    use_avg: bool = True,
    device="cpu",
    args: dict | None = None,
) -> MotionPrior:
    """An official MDM checkpoint (e.g. ``humanml_trans_enc_512/model000475000.pt``) as a ``MotionPrior``.

    ``text_encoder`` must give the model's text_dim (512 for CLIP ViT-B/32); ``stats`` are HumanML3D's
    Mean/Std (the model works in their normalised space). ``args``: MDM's args.json (default: the one
    beside the checkpoint, when loading from a path). The head count and frame masking, which the state
    dict does not store, and where each came from, are in the prior's ``info`` (``heads``,
    ``heads_source``, ``mask_frames``, ``mask_frames_source``); so are the diffusion steps.
    """
    path = None if isinstance(path_or_state, dict) else path_or_state
    sd = path_or_state if path is None else read_official_checkpoint(path)
    if args is None:
        args = read_official_args(path)
    config, ours = convert_official_state_dict(sd, heads=heads, use_avg=use_avg, args=args)
    den = Denoiser(config)
    den.load_state_dict(ours)
    _, heads_source = official_heads(heads, args, config.latent_dim)
    _, mask_source = official_mask_frames(args)
    steps = int((args or {}).get("diffusion_steps", 1000))
    info = {
        "source": "official MDM checkpoint",
        # the file's name only: a prior's info must not carry this machine's paths
        "checkpoint": None if path is None else Path(path).name,
        "args_json": args is not None,
        "heads": config.heads,
        "heads_source": heads_source,
        "mask_frames": config.mask_frames,
        "mask_frames_source": mask_source,
        "diffusion_steps": steps,
        "ema": bool(use_avg and isinstance(sd, dict) and isinstance(sd.get("model_avg"), dict)),
        "text_encoder": getattr(text_encoder, "name", type(text_encoder).__name__),
    }
    # MDM samples with guided-diffusion's (leading) respacing: keep it, to reproduce the official model
    return MotionPrior(den, text_encoder, GaussianDiffusion(steps), stats, info, spacing="leading").to(device)
