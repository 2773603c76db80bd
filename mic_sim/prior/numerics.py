"""CPU numerics shared by everything that runs the prior under autograd.

Denormal (subnormal) floats are handled in microcode on x86 CPUs, 10-100x slower than normal ones.
Long optimisations through the DDIM chain (DNO, ProgMoGen, MIC's warm start) can drive gradients
into that range: in the first CPU protocol run one DNO cell (HSI-3 sample 6) spent 1268 s in
backward against ~20-60 s for its neighbours; with denormals flushed to zero the same cell's
backward took 64 s. Flushing changes values only below ~1.2e-38 (float32).
"""

from __future__ import annotations

_done = False


def flush_denormals() -> None:
    """Flush denormals to zero for this process (idempotent; a no-op where unsupported)."""
    global _done
    if _done:
        return
    import torch

    torch.set_flush_denormal(True)
    _done = True
