"""Unconstrained MDM: the prior's DDIM sample with CFG, constraints ignored (the reference row)."""

from __future__ import annotations

from dataclasses import dataclass

from .base import Chain, Method


@dataclass
class MDMParams:
    steps: int | str = 50  # ProgMoGen: ddim100; our shared bench default is 50 (see deviations)
    eta: float = 0.0
    guidance: float = 2.5


class UnconstrainedMDM(Method):
    """MDM (Unconstrained): DDIM, eta 0, CFG 2.5 (BENCHMARK-REFERENCE §1, §4)."""

    name = "mdm"
    label = "MDM (Unconstrained)"
    Params = MDMParams
    base_deviations = (
        "Prior: our MotionPrior trained on our mocap (see its model card) instead of the official "
        "humanml_trans_enc_512 checkpoint.",
        "Sampled at max(lengths) frames, not always 196 (frames past a motion's length are padding).",
    )

    def extra_deviations(self) -> list[str]:
        return (
            [f"DDIM {self.params.steps} steps (reference: ddim100)."]
            if str(self.params.steps) not in ("100", "ddim100")
            else []
        )

    def _generate(self, prior, prompts, lengths, constraints, seeds, timer):
        p = self.params
        chain = Chain(prior, prompts, lengths, seeds, p.steps, p.eta, p.guidance, timer)
        return chain.run(), {}
