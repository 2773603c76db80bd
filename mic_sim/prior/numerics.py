"""CPU numerics shared by everything that runs the prior under autograd.

Denormal (subnormal) floats are handled in microcode on x86 CPUs, 10-100x slower than normal ones.
Long optimisations through the DDIM chain (DNO, ProgMoGen, MIC's warm start) can drive gradients
into that range: in the first CPU protocol run one DNO cell (HSI-3 sample 6) spent 1268 s in
backward against ~20-60 s for its neighbours; with denormals flushed to zero the same cell took
125 s in all (under load). Flushing changes values only below ~1.2e-38 (float32).

The flag is process-wide CPU state, so it is only held for the duration of a generation
(:func:`denormals_flushed`) and restored afterwards: other code in the process (e.g. hypothesis,
which checks that subnormals exist) must not see it.
"""

from __future__ import annotations

from contextlib import contextmanager


def _flushing() -> bool:
    """Whether denormals are currently flushed to zero (probed: torch has no getter)."""
    import torch

    return bool((torch.tensor([1e-40], dtype=torch.float32) * 1.0)[0].item() == 0.0)


@contextmanager
def denormals_flushed():
    """Flush denormals to zero inside the block; restore the previous state on exit."""
    import torch

    before = _flushing()
    if not before:
        torch.set_flush_denormal(True)
    try:
        yield
    finally:
        if not before:
            torch.set_flush_denormal(False)
