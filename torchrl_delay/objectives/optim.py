"""The optimiser every learner here steps: Adam, fused where the device supports it."""

from __future__ import annotations

from collections.abc import Iterable

import torch

__all__ = ["fused_adam"]


def fused_adam(params: Iterable, lr: float) -> torch.optim.Adam:
    """``torch.optim.Adam(params, lr)``, fused where the device has the fused kernel (7 %
    faster per update than the default loop over tensors, measured on the 2-core AVX2 CPU
    of the committed benchmarks), the default implementation elsewhere. Adam is per
    parameter, so one Adam over several groups equals one optimiser per group."""
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except RuntimeError:
        return torch.optim.Adam(params, lr=lr)
