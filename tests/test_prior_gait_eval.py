"""The prior's gait evaluation: unseen prompts are unseen, results are deterministic and complete."""

import numpy as np
import torch

from mic_sim.data.captions import SUBJECTS
from mic_sim.prior.denoiser import DenoiserConfig, build_denoiser
from mic_sim.prior.diffusion import GaussianDiffusion
from mic_sim.prior.gait_eval import GAIT_PROMPTS, format_table, gait_eval, low_motion_measures
from mic_sim.prior.model import MotionPrior
from mic_sim.prior.text import HashTextEncoder


def test_unseen_walking_prompts_cannot_be_made_by_our_caption_templates():
    """Every template caption starts with one of SUBJECTS or 'a/an <adjective> person'."""
    for p in GAIT_PROMPTS["walk_unseen"]:
        assert not p.startswith(SUBJECTS)
        words = p.split()
        assert not (words[0] in ("a", "an") and words[2:3] == ["person"])


def _tiny_prior():
    torch.manual_seed(0)
    den = build_denoiser(DenoiserConfig(latent_dim=16, layers=1, heads=2, ff_size=32, text_dim=8))
    return MotionPrior(den, HashTextEncoder(8), GaussianDiffusion(), (np.zeros(263), np.ones(263) * 0.05))


def test_gait_eval_is_deterministic_and_reports_every_group():
    prior = _tiny_prior()
    groups = {"walk_seen": ("a person walks forward.",), "low": ("a person rolls forward.",)}
    a = gait_eval(prior, steps=(2, 3), samples=2, length=16, groups=groups)
    b = gait_eval(prior, steps=(2, 3), samples=2, length=16, groups=groups)
    for res in (a, b):
        for r in res.values():
            r.pop("wall_s")
    assert a == b
    assert set(a) == {"ddim2", "ddim3"}
    assert {"planted_share", "stance_slide", "skating_ratio", "bone_dev_p95"} <= set(a["ddim2"]["walk_seen"])
    assert "stand_low_stand" in a["ddim3"]["low"]
    assert "| ddim2 | walk_seen |" in format_table(a)
    lead = gait_eval(prior, steps=(3,), samples=2, length=16, groups=groups, spacing="leading")
    lead["ddim3"].pop("wall_s")
    assert lead["ddim3"] != a["ddim3"]  # the spacing reaches the sampler
    for kw in ({"guidance": 1.0}, {"eta": 1.0}):  # so do the CFG scale and DDIM's eta
        other = gait_eval(prior, steps=(3,), samples=2, length=16, groups=groups, **kw)
        other["ddim3"].pop("wall_s")
        assert other["ddim3"] != a["ddim3"], kw


def test_low_motion_measure():
    t = 40
    j = np.zeros((3, t, 22, 3))
    j[:, :, 15, 1] = 1.6
    j[0, 20, 15, 1] = 0.4  # stand, low, stand
    j[1, 20:, 15, 1] = 0.4  # ends low
    m = low_motion_measures(j, np.array([t, t, t]))
    assert m["stand_low_stand"] == 1 / 3 and m["head_below_0.5"] == 2 / 3
    assert m["head_min_mean"] == (0.4 + 0.4 + 1.6) / 3
    # the length cuts the motion: sample 1 judged on its first 20 frames only never goes low
    m = low_motion_measures(j, np.array([t, 20, t]))
    assert m["stand_low_stand"] == 1 / 3 and m["head_min_mean"] == (0.4 + 1.6 + 1.6) / 3
