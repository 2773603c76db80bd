"""The shared warm start and its own row, "Warm start only" (issue #18).

MIC's paper (Sec. 4) warm-starts from "the optimization strategy used in prior methods [DNO,
ProgMoGen]" and then applies the step-wise control. The benchmark computes that warm start once per
task sample and lets every row that starts from it (MIC, its ablations, Baselines A-D) read it, so the
rows differ only in what they do after x_T. This row is the warm start itself:

1. x_T is optimised by DNO's noise optimiser (``optimize_noise``: Adam, lr warm-up and cosine decay,
   per-sample normalised gradients, the decorrelation regulariser) on the differentiable terms
   (objectives + criteria surrogates, as DNO's row) with DNO's budget, through the deterministic
   (eta = 0) DDIM chain of ``steps`` steps that the warm-started rows then run, the prompt kept (DNO's
   row optimises with the empty prompt; MIC conditions on the text, and x_T is optimal only for the
   chain it was optimised through);
2. the optimised x_T (after the last update) is sampled through that same chain with no step-wise
   control: the motion of this row. ``info["noise"]`` holds x_T (N, F, 263) for the rows that
   continue from it.

"MIC vs Warm start only" is then what MIC's step-wise control adds; "Warm start only vs MDM" what the
warm start achieves; DNO's row differs from this one by the empty prompt and by returning the last
forward pass (after K - 1 updates) instead of a sample from x_T after K.
"""

from __future__ import annotations

from dataclasses import dataclass

from .base import Chain, Method, differentiable_terms
from .noise_opt import DNOParams, optimize_noise, terms_loss_fn


@dataclass
class WarmStartParams:
    # DNO's row's defaults (the benchmark copies the run's DNO budget over them, grid.WARM_START_FROM_DNO)
    iters: int = DNOParams.iters
    lr: float = DNOParams.lr
    warmup: int = DNOParams.warmup
    decorrelate_scale: float = DNOParams.decorrelate_scale
    normalize_grad: bool = DNOParams.normalize_grad
    guidance: float = DNOParams.guidance
    text_condition: bool = True  # MIC's warm start keeps the prompt (DNO's row: the empty prompt)
    steps: int | str = 50  # the chain optimised through and sampled; the benchmark sets the run's steps
    checkpoint: bool = False
    batch_size: int = 8


class WarmStartOnly(Method):
    """The shared warm start (DNO's optimiser and budget, prompt kept) sampled with no step-wise control."""

    name = "warm_start"
    label = "Warm start only"
    Params = WarmStartParams
    base_deviations = (
        "Warm start only (ours, not a paper row): the shared warm-start x_T sampled through the same "
        "deterministic chain with no step-wise control; MIC, its ablations and Baselines A-D start from "
        "this x_T.",
    )

    def extra_deviations(self) -> list[str]:
        p = self.params
        text = "prompt kept; DNO's row optimises with the empty prompt" if p.text_condition else (
            "empty prompt, as DNO's row")
        return [
            f"Warm start: {p.iters} iterations of DNO's noise optimiser (lr {p.lr:g}, lr warm-up "
            f"{p.warmup}, cosine decay, normalised gradients: {p.normalize_grad}, decorrelation "
            f"x{p.decorrelate_scale:g}) through the {p.steps}-step DDIM chain with "
            f"eta = 0 that the rows starting from it run ({text}); the paper does not give its warm-start "
            "budget.",
        ]

    def _generate(self, prior, prompts, lengths, constraints, seeds, timer):
        p = self.params
        terms, ignored = differentiable_terms(constraints)
        info = {"ignored": ignored}
        chain = Chain(prior, prompts, lengths, seeds, p.steps, 0.0, p.guidance, timer)
        if terms:
            res = optimize_noise(
                prior, prompts, lengths, seeds, terms_loss_fn(terms),
                iters=p.iters, lr=p.lr, ode_steps=p.steps, warmup=p.warmup, cosine=True,
                normalize_grad=p.normalize_grad, decorrelate_scale=p.decorrelate_scale, guidance=p.guidance,
                text_override=None if p.text_condition else "", checkpoint=p.checkpoint,
                batch_size=p.batch_size, timer=timer,
            )
            z = res.noise
            info.update(iterations=int(res.loss_history.shape[0]), loss_first=res.loss_history[0].tolist(),
                        loss_last=res.loss_history[-1].tolist(), seconds_per_iter=res.seconds_per_iter)
        else:  # nothing differentiable to optimise: the seed's x_T
            z = chain.initial_noise()
            info["iterations"] = 0
        x = chain.run(init_noise=z.detach())
        info["noise"] = z.detach().cpu().numpy().astype("float32")
        return x, info

