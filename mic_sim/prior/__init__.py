"""mic_sim.prior: text-conditioned motion diffusion prior (MDM-structured transformer or 1-D conv
U-Net) and the DDIM control seam."""

from .denoiser import OFFICIAL_MDM_CONFIG, Denoiser, DenoiserConfig, cfg_x0
from .diffusion import GaussianDiffusion, cosine_betas, frame_mask
from .model import MotionPrior, default_checkpoint_path, load_official_mdm, load_prior
from .sampler import Control, DDIMScheduler, StepOutput, StepState, draw_noise, sample_loop, space_timesteps
from .text import HashTextEncoder, MiniLMTextEncoder, TextEncoder, get_text_encoder

__all__ = [
    "OFFICIAL_MDM_CONFIG",
    "Denoiser",
    "DenoiserConfig",
    "cfg_x0",
    "GaussianDiffusion",
    "cosine_betas",
    "frame_mask",
    "MotionPrior",
    "default_checkpoint_path",
    "load_official_mdm",
    "load_prior",
    "Control",
    "DDIMScheduler",
    "StepOutput",
    "StepState",
    "draw_noise",
    "sample_loop",
    "space_timesteps",
    "HashTextEncoder",
    "MiniLMTextEncoder",
    "TextEncoder",
    "get_text_encoder",
]
