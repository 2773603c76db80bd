"""MDM Edit and PriorMDM-style inpainting (BENCHMARK-REFERENCE §4).

Both start from the unconstrained sample x_u and build an inpainting reference and mask:

- mask M = root channels [0, 1, 2] on all frames + the ric channels of the constraints' scope
  (scope joints on scope frames; the pelvis' root-height channel 3 when the pelvis is in scope);
- reference r = x_u with those ric channels rewritten to the target. The reference rewrites them
  analytically (``reverse_pose``) for its three tasks; for a generic constraint we obtain the target
  by ``target_iters`` Adam steps (lr ``target_lr``, metres) of the constraint losses (objectives +
  surrogates) on the *raw* ric channels of x_u, decoded to joints. ric channels are joint positions
  in the root frame, so moving them moves exactly the scoped joints: this is the "gradient steps on
  the joints, re-encoded to ric" of the brief, without a lossy re-encode.

MDM Edit: a second DDIM pass from the same x_T in which x̂0 is replaced by r on M at every step
(``gaussian_diffusion.py:328-340``): x̂0 <- x̂0 (1 - M) + r M.
PriorMDM: the same inpainting with x_T initialised as noise (1 - M) + r M (DiffusionBlending), but
with our single prior: PriorMDM's two fine-tuned models (left_wrist / root_horizontal) and their
ModelBlender do not exist for our prior, so this row is PriorMDM's sampling path only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..motion.features import FEATURE_SLICES, decode, feature_mask
from .base import Chain, Method, differentiable_terms, total_loss

ROOT_EDIT_CHANNELS = (0, 1, 2)  # rot_vel, lin_vel x/z: the root trajectory is kept from x_u


def _scope_mask(sc, frames: int, ric: np.ndarray) -> np.ndarray | None:
    fr = None if sc.frames is None else [f for f in sc.frames if -frames <= f < frames]
    if fr is not None and not fr:
        return None
    cols = ric.copy()
    if sc.joints is None or 0 in sc.joints:
        cols[3] = True
    return feature_mask(frames, fr, sc.joints, include_root=False) & cols[None]


def editable_mask(constraints, frames: int, n: int | None = None) -> np.ndarray:
    """Bool mask of the ric channels (and root height for the pelvis) in the constraints' scopes.

    (F, 263) when ``n`` is None; else (n, F, 263), using per-row scopes where a constraint has them
    (``row_scopes()`` of stacked per-sample constraints), so that one motion's key frames do not mask
    another's.
    """
    ric = np.zeros(263, bool)
    ric[FEATURE_SLICES["ric"]] = True
    out = np.zeros((frames, 263) if n is None else (n, frames, 263), bool)
    for c in constraints:
        rows = getattr(c, "row_scopes", None)
        scopes = rows() if (n is not None and callable(rows)) else None
        if scopes is not None and len(scopes) == n:
            for i, sc in enumerate(scopes):
                m = _scope_mask(sc, frames, ric)
                if m is not None:
                    out[i] |= m
            continue
        m = _scope_mask(c.scope, frames, ric)
        if m is not None:
            out |= m
    return out


def inpainting_mask(edit: np.ndarray) -> np.ndarray:
    m = edit.copy()
    m[..., list(ROOT_EDIT_CHANNELS)] = True
    return m


def edit_reference(
    prior, x_u: torch.Tensor, edit: np.ndarray, terms, lengths: np.ndarray, iters: int, lr: float, timer
) -> tuple[torch.Tensor, dict]:
    """r: x_u with the edit channels optimised for the summed term losses (raw feature units, metres)."""
    raw = prior.to_features(x_u).detach()
    m = torch.as_tensor(edit, dtype=raw.dtype, device=raw.device)
    m = m[None] if m.ndim == 2 else m
    delta = torch.zeros_like(raw, requires_grad=True)
    opt = torch.optim.Adam([delta], lr=lr)
    first = last = None
    with torch.enable_grad():
        for k in range(iters if terms else 0):
            with timer("decode"):
                joints = decode(raw + delta * m)
            loss = total_loss(terms, joints, lengths)
            if k == 0:
                first = loss.detach().cpu().numpy().tolist()
            opt.zero_grad()
            loss.sum().backward()
            opt.step()
        if terms:
            with torch.no_grad():
                last = total_loss(terms, decode(raw + delta * m), lengths).cpu().numpy().tolist()
    edited = raw + delta.detach() * m
    mean = torch.as_tensor(prior.mean, dtype=raw.dtype, device=raw.device)
    std = torch.as_tensor(prior.std, dtype=raw.dtype, device=raw.device)
    return (edited - mean) / std, {"reference_loss_before": first, "reference_loss_after": last}


@dataclass
class EditParams:
    steps: int | str = 50
    guidance: float = 2.5
    target_iters: int = 100
    target_lr: float = 1e-2


class MDMEdit(Method):
    """MDM Edit: x̂0 inpainting of root + controlled joints from the edited unconstrained sample."""

    name = "mdm_edit"
    label = "MDM Edit"
    Params = EditParams
    init_blend = False
    base_deviations = (
        "Reference target by Adam steps of the constraint losses on the scoped ric channels (the reference "
        "rewrites the controlled joint analytically with reverse_pose for HSI-1/GEO-1/HOI-1).",
        "Mask from the constraint scopes (per motion): root channels 0-2 on all frames + ric of scoped "
        "joints on scoped frames (all three ric coordinates; the reference's HSI-1 mask has the head y "
        "channel only).",
        "No GEO-1/HOI-1 plane fit or rigid post-transform.",
    )

    def extra_deviations(self) -> list[str]:
        return [f"DDIM {self.params.steps} steps for both passes (reference: ddim100)."]

    def _generate(self, prior, prompts, lengths, constraints, seeds, timer):
        p = self.params
        terms, ignored = differentiable_terms(constraints)
        chain = Chain(prior, prompts, lengths, seeds, p.steps, 0.0, p.guidance, timer)
        x_u = chain.run()
        edit = editable_mask(terms, chain.frames, chain.n)
        ref, info = edit_reference(prior, x_u, edit, terms, chain.len_np, p.target_iters, p.target_lr, timer)
        mask = torch.as_tensor(inpainting_mask(edit), dtype=x_u.dtype, device=x_u.device)  # (N, F, 263)

        def inpaint(x, t, fn):
            x0 = fn(x, t)
            reps = x0.shape[0] // ref.shape[0]
            r = ref if reps == 1 else torch.repeat_interleave(ref, reps, 0)
            mk = mask if reps == 1 else torch.repeat_interleave(mask, reps, 0)
            return x0 * (1 - mk) + r * mk

        init = None
        if self.init_blend:
            init = chain.initial_noise() * (1 - mask) + ref * mask
        out = chain.run(init_noise=init, x0_wrap=inpaint)
        info.update(
            {"ignored": ignored, "mask_fraction": float(mask.mean()), "edit_channels": int(edit.sum())}
        )
        return out, info


class PriorMDM(MDMEdit):
    """PriorMDM's sampling path on our prior: x_T = noise (1 - M) + r M, then x̂0 inpainting each step."""

    name = "priormdm"
    label = "PriorMDM"
    init_blend = True
    base_deviations = MDMEdit.base_deviations + (
        "NOT PriorMDM's models: the two fine-tuned PriorMDM checkpoints (left_wrist_finetuned, "
        "root_horizontal_finetuned) and ModelBlender do not exist for our prior; only the "
        "blending/inpainting "
        "sampling path (x_T = noise*(1-mask) + ref*mask, x0 inpainting at every step) is reproduced.",
        "No goal relaxation (ddim_relax_inpaint) and no rigid post-transform.",
    )
