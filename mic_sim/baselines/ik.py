"""IK and IK+Reg (ProgMoGen baselines, BENCHMARK-REFERENCE §4): Adam directly on the normalised
feature tensor of the unconstrained sample.

IK:      minimise  sum_k loss_k(joints(f))
IK+Reg:  minimise  sum_k loss_k(joints(f)) + reg * mean_{t, c<193} (f[t+1, c] - f[t, c])^2

on features_norm f (N, F, 263); joints(f) through the differentiable recover-from-ric decoder.
Adam is element-wise, so one batched optimisation of the summed per-motion losses equals the
reference's per-sample (batch size 1) loops.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .base import Chain, Method, differentiable_terms, total_loss

REG_CHANNELS = 193  # root 4 + ric 63 + rot6d 126 (eval_task_hsi1_ikreg_config.py:46-51)


def temporal_smoothness(
    f: torch.Tensor, lengths: torch.Tensor | None = None, channels: int = REG_CHANNELS
) -> torch.Tensor:
    """(N,) mean over frames and channels 0..channels-1 of (f[t+1] - f[t])^2 (normalised features).

    The reference averages over all 196 frames; with ``lengths`` only differences inside a motion count.
    """
    d = (f[:, 1:, :channels] - f[:, :-1, :channels]).pow(2).mean(-1)  # (N, F-1)
    if lengths is None:
        return d.mean(1)
    valid = (torch.arange(d.shape[1], device=f.device)[None] < (lengths - 1)[:, None]).to(f.dtype)
    return (d * valid).sum(1) / valid.sum(1).clamp_min(1)


@dataclass
class IKParams:
    lr: float = 1e-2
    iters: int = 100
    lr_decay_at: int | None = None  # iteration from which lr x 0.1 (reference HSI-3: 100 of 120)
    reg: float = 0.0
    steps: int | str = 50
    guidance: float = 2.5


@dataclass
class IKRegParams(IKParams):
    reg: float = 1.0


class IK(Method):
    """IK: Adam on the unconstrained sample's features_norm (defaults: HSI-1's lr 1e-2 x 100).

    Per-task reference settings (pass as overrides): HSI-3 lr 1e-2, iters 120, lr_decay_at 100;
    GEO-1 lr 2e-2 x 100; HOI-1 lr 0.1 x 80.
    """

    name = "ik"
    label = "IK"
    Params = IKParams
    base_deviations = (
        "Joints by recover-from-ric (the reference IK uses FK on the rot6d channels with a skeleton "
        "template).",
        "GEO-1/HOI-1 plane fitting and the rigid post-transform (goal relaxation) are not applied: "
        "the method "
        "sees only the constraint interface.",
        "Criteria enter through their differentiable surrogate().",
    )

    def extra_deviations(self) -> list[str]:
        return [f"Unconstrained start sample from DDIM {self.params.steps} (reference: ddim100)."]

    def _generate(self, prior, prompts, lengths, constraints, seeds, timer):
        p = self.params
        terms, ignored = differentiable_terms(constraints)
        chain = Chain(prior, prompts, lengths, seeds, p.steps, 0.0, p.guidance, timer)
        f0 = chain.run()
        f = f0.clone().requires_grad_(True)
        opt = torch.optim.Adam([f], lr=p.lr)
        history = []
        with torch.enable_grad():
            for k in range(p.iters):
                if p.lr_decay_at is not None and k == p.lr_decay_at:
                    for g in opt.param_groups:
                        g["lr"] = p.lr * 0.1
                with timer("decode"):
                    joints = prior.to_joints(f)
                loss = total_loss(terms, joints, chain.len_np)
                obj = loss
                if p.reg:
                    obj = obj + p.reg * temporal_smoothness(f, chain.len_t)
                history.append(loss.detach().cpu().numpy())
                opt.zero_grad()
                with timer("backward"):
                    obj.sum().backward()
                opt.step()
        return f.detach(), {
            "loss_first": history[0].tolist() if history else None,
            "loss_last": history[-1].tolist() if history else None,
            "ignored": ignored,
        }


class IKReg(IK):
    """IK+Reg: IK plus 1.0 x temporal smoothness on channels 0..192 (eval_task_hsi1_ikreg_config.py)."""

    name = "ik_reg"
    label = "IK+Reg."
    Params = IKRegParams
