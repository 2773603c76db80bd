"""Geometric training losses on the decoded joints: MDM's foot contact and joint velocity, and bone length.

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

L_bone (not MDM's) = mean over valid frames and the 21 bones of (|J_i − J_parent(i)| of x̂0 − the same of x0)²,
in m². HumanML3D's decode places every joint from its own ric channels, so nothing but the data keeps
a bone rigid: our run-10 prior's walks have bone lengths off by 28 % (p95) where real motion is rigid
(issue #17). MDM's L_pos would also pin bones, but it pins everything else in the frame too.

The diffusion code knows nothing of motion: :meth:`GaussianDiffusion.training_loss` takes this as
its ``extra`` term, a function of (x̂0, x0, valid-frame mask) returning a per-sample loss.
"""

from __future__ import annotations

import torch

from mic_sim.motion.features import FEATURE_SLICES, FOOT_CONTACT_JOINTS, decode
from mic_sim.motion.skeleton import FPS, PARENTS

__all__ = ["GeometricLoss"]


class GeometricLoss(torch.nn.Module):
    """Per-sample ``foot_weight · L_foot + velocity_weight · L_vel`` (m²/s²) ``+ bone_weight · L_bone`` (m²)
    for normalised features.

    ``mean``/``std`` are the feature statistics the model was trained in (x = (f − mean) / std).
    Contacts come from the ground truth's foot channels (HumanML3D labels, 1 = planted).
    """

    def __init__(self, mean, std, foot_weight: float = 1.0, velocity_weight: float = 1.0, fps: float = FPS,
                 bone_weight: float = 0.0):
        super().__init__()
        self.register_buffer("mean", torch.as_tensor(mean, dtype=torch.float32).reshape(-1))
        self.register_buffer("std", torch.as_tensor(std, dtype=torch.float32).reshape(-1))
        if self.mean.shape[0] != 263 or self.std.shape[0] != 263:
            raise ValueError(
                f"feature stats must have 263 entries, got {self.mean.shape[0]}/{self.std.shape[0]}"
            )
        if foot_weight < 0 or velocity_weight < 0 or bone_weight < 0:
            raise ValueError("geometric loss weights must be >= 0")
        self.bone_weight = float(bone_weight)
        self.foot_weight, self.velocity_weight, self.fps = (
            float(foot_weight),
            float(velocity_weight),
            float(fps),
        )

    def terms(self, pred: torch.Tensor, x0: torch.Tensor, mask: torch.Tensor) -> dict[str, torch.Tensor]:
        """Per-sample ``{"foot": (B,), "velocity": (B,), "bone": (B,)}`` before weighting."""
        if pred.shape != x0.shape or pred.ndim != 3:
            raise ValueError(
                f"pred and x0 must both be (B, F, 263), got {tuple(pred.shape)} / {tuple(x0.shape)}"
            )
        f_pred = pred.float() * self.std + self.mean
        f_gt = x0.float() * self.std + self.mean
        j_pred, j_gt = decode(f_pred), decode(f_gt)  # (B, F, 22, 3) m
        v_pred = torch.diff(j_pred, dim=1) * self.fps  # (B, F-1, 22, 3) m/s
        v_gt = torch.diff(j_gt, dim=1) * self.fps
        m = mask.float()
        trans = m[:, 1:] * m[:, :-1]  # both ends of the transition valid
        n_trans = trans.sum(1).clamp_min(1.0)
        vel = (((v_pred - v_gt) ** 2).sum(-1).mean(-1) * trans).sum(1) / n_trans
        # row t's contact label describes the transition t -> t+1 (features.encode)
        contact = (f_gt[:, :-1, FEATURE_SLICES["foot"]] > 0.5).float() * trans[..., None]  # (B, F-1, 4)
        feet = list(FOOT_CONTACT_JOINTS)
        foot_v2 = ((v_pred[:, :, feet] - v_gt[:, :, feet]) ** 2).sum(-1)  # (B, F-1, 4)
        foot = (foot_v2 * contact).sum((1, 2)) / (n_trans * len(FOOT_CONTACT_JOINTS))
        child, parent = list(range(1, len(PARENTS))), list(PARENTS[1:])
        bones_pred = (j_pred[:, :, child] - j_pred[:, :, parent]).norm(dim=-1)  # (B, F, 21)
        bones_gt = (j_gt[:, :, child] - j_gt[:, :, parent]).norm(dim=-1)
        bone = (((bones_pred - bones_gt) ** 2).mean(-1) * m).sum(1) / m.sum(1).clamp_min(1.0)
        return {"foot": foot, "velocity": vel, "bone": bone}

    def forward(self, pred: torch.Tensor, x0: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        t = self.terms(pred, x0, mask)
        out = self.foot_weight * t["foot"] + self.velocity_weight * t["velocity"]
        return out + self.bone_weight * t["bone"] if self.bone_weight > 0 else out
