"""The whole official stack in one prior id: MDM's checkpoint + CLIP ViT-B/32 + HumanML3D's Mean/Std.

A prior id is what ``--prior`` and ``$MIC_SIM_PRIOR`` take everywhere (``load_prior`` resolves it):

* ``shipped`` (or nothing): the shipped checkpoint;
* a path: one of our ``mic_sim.prior`` checkpoints;
* ``official:CKPT[,stats=DIR][,clip=PATH][,tokenizer=PATH][,heads=N]``: an official MDM checkpoint
  (e.g. ``save/humanml_trans_enc_512/model000475000.pt``, with its ``args.json`` beside it when
  present), CLIP's text tower with MDM's handling (``mic_sim.prior.clip_text``: weights from ``clip``,
  the checkpoint's own ``clip_model.*``, ``$MIC_SIM_CLIP``, ``~/.cache/clip/ViT-B-32.pt`` or the Hugging
  Face cache), and the normalisation of ``stats``: a HumanML3D folder (its Mean.npy / Std.npy), a
  stats .npz, or by default Mean.npy / Std.npy beside the checkpoint.

The commands build the id from ``--prior official:CKPT --stats HML_DIR [--clip PATH]``
(:func:`prior_spec_from_args`); :func:`resolve_prior` is the function to call with one.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from mic_sim.errors import UserError

__all__ = ["OFFICIAL_PREFIX", "parse_prior_spec", "official_prior_spec", "prior_spec_from_args",
           "prior_files", "resolve_stats", "load_official_stack", "resolve_prior"]

OFFICIAL_PREFIX = "official:"
SPEC_KEYS = ("stats", "clip", "tokenizer", "heads")
_OPTION = re.compile(r",(" + "|".join(SPEC_KEYS) + r")=")


def parse_prior_spec(spec: str) -> tuple[str, dict]:
    """``"official:CKPT,stats=DIR,..."`` -> (CKPT, {"stats": DIR, ...}). Only the known keys split the
    string, so a comma elsewhere in a path is kept."""
    if not spec.startswith(OFFICIAL_PREFIX):
        raise ValueError(f"not an official prior id: {spec!r}")
    body = spec[len(OFFICIAL_PREFIX):]
    parts = _OPTION.split(body)
    path, opts = parts[0], {}
    for key, val in zip(parts[1::2], parts[2::2]):
        if key in opts:
            raise UserError(f"prior id {spec!r}: {key}= given twice")
        opts[key] = val
    if not path:
        raise UserError(f"prior id {spec!r}: no checkpoint path after '{OFFICIAL_PREFIX}'")
    if "heads" in opts:
        try:
            opts["heads"] = int(opts["heads"])
        except ValueError:
            raise UserError(f"prior id {spec!r}: heads= takes a whole number") from None
    return path, opts


def official_prior_spec(checkpoint, stats=None, clip=None, tokenizer=None, heads=None) -> str:
    """The prior id of an official checkpoint with its options (see the module docstring)."""
    spec = OFFICIAL_PREFIX + os.fspath(checkpoint)
    for key, val in (("stats", stats), ("clip", clip), ("tokenizer", tokenizer), ("heads", heads)):
        if val is not None:
            spec += f",{key}={os.fspath(val) if not isinstance(val, int) else val}"
    return spec


def prior_spec_from_args(args) -> str | None:
    """``--prior`` combined with ``--stats`` / ``--clip`` (where the command has them) into one prior id."""
    prior = getattr(args, "prior", None)
    stats, clip = getattr(args, "stats", None), getattr(args, "clip", None)
    if stats is None and clip is None:
        return prior
    if not (prior or "").startswith(OFFICIAL_PREFIX):
        raise UserError("--stats / --clip belong to an official MDM checkpoint: --prior official:CKPT")
    path, opts = parse_prior_spec(prior)
    for key, val in (("stats", stats), ("clip", clip)):
        if val is not None:
            if key in opts and opts[key] != val:
                raise UserError(f"--{key} {val} contradicts {key}={opts[key]} in --prior")
            opts[key] = val
    return official_prior_spec(path, **opts)


def prior_files(spec) -> list[Path]:
    """The files a prior id's weights and statistics come from (for fingerprinting a prior): the
    checkpoint (and its args.json) and the stats / clip paths given, or just the path of a plain id."""
    spec = os.fspath(spec)
    if not spec.startswith(OFFICIAL_PREFIX):
        return [Path(spec)]
    path, opts = parse_prior_spec(spec)
    files = [Path(path), Path(path).parent / "args.json"]
    for key in ("stats", "clip", "tokenizer"):
        if key in opts:
            p = Path(opts[key]).expanduser()
            files += [p / "Mean.npy", p / "Std.npy"] if key == "stats" and p.is_dir() else [p]
    return [f for f in files if f.exists()]


def resolve_stats(stats, checkpoint=None):
    """A ``FeatureStats`` from a HumanML3D folder, a stats .npz or a folder with stats.npz; by default
    Mean.npy / Std.npy beside ``checkpoint``."""
    from mic_sim.data.humanml3d import load_humanml3d_stats
    from mic_sim.motion.stats import FeatureStats

    if stats is None:
        beside = Path(checkpoint).parent if checkpoint is not None else None
        if beside is not None and (beside / "Mean.npy").is_file() and (beside / "Std.npy").is_file():
            return load_humanml3d_stats(beside)
        raise UserError("the official MDM works in HumanML3D's normalised space: pass --stats HML_DIR "
                        "(the HumanML3D folder with Mean.npy and Std.npy)")
    p = Path(stats).expanduser()
    if p.is_dir() and (p / "Mean.npy").is_file():
        return load_humanml3d_stats(p)
    if p.is_dir() and (p / "stats.npz").is_file():
        return FeatureStats.load(p / "stats.npz")
    if p.is_file():
        return FeatureStats.load(p)
    raise UserError(f"--stats {p}: no Mean.npy / Std.npy (a HumanML3D folder) nor a stats .npz there")


def load_official_stack(checkpoint, stats=None, clip=None, tokenizer=None, heads: int | None = None,
                        device="cpu", use_avg: bool = True, text_encoder=None):
    """Official MDM + CLIP (MDM's handling) + HumanML3D Mean/Std as one ``MotionPrior``.

    ``text_encoder`` replaces CLIP (tests; any 512-d encoder). The prior's ``info`` says which files
    were used (names only) and every assumption the loader made (``heads_source``,
    ``mask_frames_source``)."""
    from .clip_text import load_clip_text_encoder
    from .model import load_official_mdm, read_official_args, read_official_checkpoint

    sd = read_official_checkpoint(checkpoint)
    args = read_official_args(checkpoint)
    st = resolve_stats(stats, checkpoint)
    if text_encoder is None:
        inner = sd["model"] if isinstance(sd.get("model"), dict) else sd
        text_encoder = load_clip_text_encoder(weights=clip, tokenizer=tokenizer, mdm_state=inner,
                                              device=device)
    prior = load_official_mdm(sd, text_encoder, st, heads=heads, use_avg=use_avg, device=device, args=args)
    prior.info.update({
        "checkpoint": Path(checkpoint).name,
        "args_json": args is not None,
        "stats": "Mean.npy / Std.npy beside the checkpoint" if stats is None else Path(stats).name,
        "clip_weights": Path(str(getattr(text_encoder, "source", ""))).name or None,
    })
    return prior


def resolve_prior(spec=None, stats=None, clip=None, tokenizer=None, heads: int | None = None, device="cpu",
                  text_encoder=None):
    """The prior a prior id names (module docstring); the keyword options add to an official id."""
    from .model import load_prior

    if spec in (None, "", "shipped"):
        if any(v is not None for v in (stats, clip, tokenizer, heads)):
            raise UserError("stats / clip / heads are options of an official MDM checkpoint (official:CKPT)")
        return load_prior(None, device, text_encoder)
    spec = os.fspath(spec)
    if not spec.startswith(OFFICIAL_PREFIX):
        return load_prior(spec, device, text_encoder)
    path, opts = parse_prior_spec(spec)
    for key, val in (("stats", stats), ("clip", clip), ("tokenizer", tokenizer), ("heads", heads)):
        if val is not None:
            opts[key] = val
    return load_official_stack(path, device=device, text_encoder=text_encoder, **opts)
