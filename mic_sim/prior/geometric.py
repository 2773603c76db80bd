"""MDM's geometric training losses on the decoded joints: foot contact and joint velocity.

MDM (Tevet et al. 2023, §3) adds to the x0 loss
    L_foot = 1/(F-1) Σ_t ‖(FK(x̂0)_{t+1} − FK(x̂0)_t) · f_t‖²   (f_t: ground-truth foot contacts)
    L_vel  = 1/(F-1) Σ_t ‖(x0_{t+1} − x0_t) − (x̂0_{t+1} − x̂0_t)‖²
on joint positions. Our L_foot compares with the ground truth's foot velocity on the contact frames
(‖Δx̂0 − Δx0‖² · f_t): HumanML3D's contact label is loose (|ΔP|² < 0.002 m², i.e. up to 0.9 m/s), so
MDM's form has an irreducible part (0.018 m²/s² on our validation clips) that would pull moving feet
to a stop; on truly planted feet (real toes move 0.007 m/s) both forms agree.

Why: our first prior, trained on the x0 loss alone, glided its feet (skating 8.6× the real test
motions; median toe speed 0.64 m/s on frames with the toes below 5 cm): in the
normalised 263-d space a planted foot is a small part of the error, and the world foot velocity is
the sum of the root velocity and the ric change, which the x0 loss does not couple. These terms
measure exactly that sum, in m/s, so their weights read in physical units.

The diffusion code knows nothing of motion: :meth:`GaussianDiffusion.training_loss` takes this as
its ``extra`` term, a function of (x̂0, x0, valid-frame mask) returning a per-sample loss.
"""

from __future__ import annotations

import torch

from mic_sim.motion.features import FEATURE_SLICES, FOOT_CONTACT_JOINTS, decode
from mic_sim.motion.skeleton import FPS

__all__ = ["GeometricLoss"]


class GeometricLoss(torch.nn.Module):
    """Per-sample ``foot_weight · L_foot + velocity_weight · L_vel`` (m²/s²) for normalised features.

    ``mean``/``std`` are the feature statistics the model was trained in (x = (f − mean) / std).
    Contacts come from the ground truth's foot channels (HumanML3D labels, 1 = planted).
    """

    def __init__(self, mean, std, foot_weight: float = 1.0, velocity_weight: float = 1.0, fps: float = FPS):
        super().__init__()
        self.register_buffer("mean", torch.as_tensor(mean, dtype=torch.float32).reshape(-1))
        self.register_buffer("std", torch.as_tensor(std, dtype=torch.float32).reshape(-1))
        if self.mean.shape[0] != 263 or self.std.shape[0] != 263:
            raise ValueError(
                f"feature stats must have 263 entries, got {self.mean.shape[0]}/{self.std.shape[0]}"
            )
        if foot_weight < 0 or velocity_weight < 0:
            raise ValueError("geometric loss weights must be >= 0")
        self.foot_weight, self.velocity_weight, self.fps = (
            float(foot_weight),
            float(velocity_weight),
            float(fps),
        )

    def terms(self, pred: torch.Tensor, x0: torch.Tensor, mask: torch.Tensor) -> dict[str, torch.Tensor]:
        """Per-sample ``{"foot": (B,), "velocity": (B,)}`` before weighting."""
        if pred.shape != x0.shape or pred.ndim != 3:
            raise ValueError(
                f"pred and x0 must both be (B, F, 263), got {tuple(pred.shape)} / {tuple(x0.shape)}"
            )
        f_pred = pred.float() * self.std + self.mean
        f_gt = x0.float() * self.std + self.mean
        v_pred = torch.diff(decode(f_pred), dim=1) * self.fps  # (B, F-1, 22, 3) m/s
        v_gt = torch.diff(decode(f_gt), dim=1) * self.fps
        m = mask.float()
        trans = m[:, 1:] * m[:, :-1]  # both ends of the transition valid
        n_trans = trans.sum(1).clamp_min(1.0)
        vel = (((v_pred - v_gt) ** 2).sum(-1).mean(-1) * trans).sum(1) / n_trans
        # row t's contact label describes the transition t -> t+1 (features.encode)
        contact = (f_gt[:, :-1, FEATURE_SLICES["foot"]] > 0.5).float() * trans[..., None]  # (B, F-1, 4)
        feet = list(FOOT_CONTACT_JOINTS)
        foot_v2 = ((v_pred[:, :, feet] - v_gt[:, :, feet]) ** 2).sum(-1)  # (B, F-1, 4)
        foot = (foot_v2 * contact).sum((1, 2)) / (n_trans * len(FOOT_CONTACT_JOINTS))
        return {"foot": foot, "velocity": vel}

    def forward(self, pred: torch.Tensor, x0: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        t = self.terms(pred, x0, mask)
        return self.foot_weight * t["foot"] + self.velocity_weight * t["velocity"]
