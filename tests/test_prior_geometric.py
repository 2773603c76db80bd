"""MDM's geometric losses (prior/geometric.py) and their seam in GaussianDiffusion.training_loss."""

import numpy as np
import pytest
import torch

from mic_sim.motion.features import FEATURE_SLICES, FOOT_CONTACT_JOINTS, decode, encode
from mic_sim.motion.synthetic import synthetic_motion
from mic_sim.prior.diffusion import GaussianDiffusion, frame_mask
from mic_sim.prior.geometric import GeometricLoss


def _features(n=2, frames=30, seed=0):
    rng = np.random.default_rng(seed)
    f = np.stack([encode(synthetic_motion(frames + 1, rng)) for _ in range(n)])
    return torch.as_tensor(f, dtype=torch.float32)


def _stats(f):
    mean = f.reshape(-1, 263).mean(0)
    std = f.reshape(-1, 263).std(0).clamp_min(1e-3)
    return mean, std


def test_zero_on_the_ground_truth_and_positive_otherwise():
    f = _features()
    mean, std = _stats(f)
    x0 = (f - mean) / std
    geo = GeometricLoss(mean, std, 1.0, 1.0)
    mask = frame_mask(None, x0.shape[1], x0.shape[0])
    assert torch.allclose(geo(x0, x0, mask), torch.zeros(2), atol=1e-6)
    noisy = x0 + 0.1 * torch.randn(x0.shape, generator=torch.Generator().manual_seed(0))
    assert (geo(noisy, x0, mask) > 0).all()


def test_velocity_term_matches_a_direct_joint_velocity_error():
    """Move one joint's ric position at one frame: L_vel = mean over joints and transitions of ‖Δv‖²."""
    f = _features(1, 20)
    mean, std = torch.zeros(263), torch.ones(263)
    pred = f.clone()
    j, t, d = 5, 7, 0.03  # joint 5 (ric channels), frame 7, 3 cm along the ric x axis
    pred[0, t, FEATURE_SLICES["ric"].start + 3 * (j - 1)] += d
    mask = frame_mask(None, f.shape[1], 1)
    vel = GeometricLoss(mean, std, 0.0, 1.0)(pred, f, mask)
    # two transitions (t-1 -> t, t -> t+1) each change by d at 20 fps, out of 22 joints x 19 transitions
    expected = 2 * (d * 20) ** 2 / (22 * (f.shape[1] - 1))
    assert vel.item() == pytest.approx(expected, rel=1e-4)
    # the perturbation is a pure displacement of that joint by d (the heading rotation keeps its norm)
    moved = (decode(pred) - decode(f)).norm(dim=-1)[0]
    assert moved[t, j].item() == pytest.approx(d, rel=1e-4) and moved.sum().item() == pytest.approx(
        d, rel=1e-4
    )


def test_foot_term_counts_only_contact_transitions_and_padding_is_ignored():
    f = _features(1, 20)
    mean, std = torch.zeros(263), torch.ones(263)
    foot = FEATURE_SLICES["foot"]
    f[..., foot] = 0.0
    left_toe = FOOT_CONTACT_JOINTS[1]  # joint 10, contact channel 1
    pred = f.clone()
    pred[0, 10, FEATURE_SLICES["ric"].start + 3 * (left_toe - 1) + 2] += 0.05
    mask = frame_mask(None, f.shape[1], 1)
    geo = GeometricLoss(mean, std, 1.0, 0.0)
    assert geo(pred, f, mask).item() == 0.0  # no contact labelled anywhere
    f[0, 9, foot.start + 1] = 1.0  # transition 9 -> 10 planted: its toe velocity error counts
    expected = (0.05 * 20) ** 2 / (len(FOOT_CONTACT_JOINTS) * (f.shape[1] - 1))
    assert geo(pred, f, mask).item() == pytest.approx(expected, rel=1e-4)
    # the same motion padded to 20 valid frames of 25: padding rows change nothing
    pad = torch.cat([f, torch.randn(1, 5, 263)], 1)
    pad_pred = torch.cat([pred, torch.randn(1, 5, 263)], 1)
    lengths = torch.tensor([f.shape[1]])
    assert geo(pad_pred, pad, frame_mask(lengths, 25)).item() == pytest.approx(expected, rel=1e-4)


def test_gradients_reach_the_prediction():
    f = _features()
    mean, std = _stats(f)
    x0 = (f - mean) / std
    pred = (x0 + 0.05).requires_grad_(True)
    GeometricLoss(mean, std)(pred, x0, frame_mask(None, x0.shape[1], 2)).sum().backward()
    assert torch.isfinite(pred.grad).all() and pred.grad.abs().sum() > 0


def test_training_loss_adds_extra_after_the_v_weighting():
    d = GaussianDiffusion(1000)
    x0 = torch.randn(3, 10, 263)
    t = torch.tensor([0, 500, 999])
    noise = torch.randn(x0.shape)
    model = lambda xt, tt: torch.zeros_like(xt)  # noqa: E731
    base = d.training_loss(model, x0, None, t, noise, "v")
    got = d.training_loss(model, x0, None, t, noise, "v", extra=lambda p, x, m: torch.full((3,), 0.5))
    assert torch.allclose(got, base + 0.5)


def test_rejects_bad_stats_and_weights():
    with pytest.raises(ValueError):
        GeometricLoss(torch.zeros(10), torch.ones(10))
    with pytest.raises(ValueError):
        GeometricLoss(torch.zeros(263), torch.ones(263), foot_weight=-1)


def test_bone_term_matches_a_direct_bone_length_error_and_ignores_padding():
    """L_bone = mean over valid frames and the 21 bones of (bone length of x̂0 − of x0)², against
    skeleton.bone_lengths on the decoded joints; a rigid motion of a whole frame leaves it at zero."""
    from mic_sim.motion.skeleton import bone_lengths

    f = _features(2, 24, seed=3)
    mean, std = torch.zeros(263), torch.ones(263)
    pred = f + 0.02 * torch.randn(f.shape, generator=torch.Generator().manual_seed(1))
    mask = frame_mask(torch.tensor([24, 15]), f.shape[1], 2)
    bone = GeometricLoss(mean, std, 0.0, 0.0, bone_weight=1.0)(pred, f, mask)
    lp, lg = bone_lengths(decode(pred).numpy())[..., 1:], bone_lengths(decode(f).numpy())[..., 1:]
    direct = [((lp[b, :n] - lg[b, :n]) ** 2).mean() for b, n in enumerate((24, 15))]
    np.testing.assert_allclose(bone.numpy(), direct, rtol=1e-4)
    # padded frames do not count, and the weights scale the term linearly
    pred_pad = pred.clone()
    pred_pad[1, 15:] += 5.0
    assert GeometricLoss(mean, std, 0.0, 0.0, bone_weight=3.0)(pred_pad, f, mask)[1].item() == pytest.approx(
        3 * direct[1], rel=1e-4
    )
    # changed root velocities (heading and ground path: every frame moves rigidly) keep every bone
    shifted = f.clone()
    shifted[:, :, FEATURE_SLICES["lin_vel"]] += 0.05
    shifted[:, :, FEATURE_SLICES["rot_vel"]] += 0.02
    assert GeometricLoss(mean, std, 0.0, 0.0, bone_weight=1.0)(shifted, f, mask).abs().max().item() < 1e-9
