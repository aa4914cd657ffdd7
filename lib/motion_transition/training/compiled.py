"""The sampler's per-frame step through ``torch.compile`` (``TrainConfig.compile_step``)."""

from __future__ import annotations

import torch

from motion_transition.models.model import TransitionSampler


def compiled_step(model: TransitionSampler):
    """``model.step`` through ``torch.compile``, for this model instance only (its state dict
    and checkpoints are unchanged). ``dt`` reaches the graph as a tensor: as a Python number
    each transition length would compile a graph of its own. Dynamo keys its cache on the code
    of ``step``, which every sampler instance shares, and falls back to eager after 8 variants
    (``recompile_limit``): a process that builds several samplers (a benchmark, a notebook)
    would reach it, so each compiled sampler starts from an empty cache."""
    torch._dynamo.reset()
    compiled = torch.compile(model.step, dynamic=False)

    def step(state, target, dt, hidden, noise=None, **kwargs):
        if not torch.is_tensor(dt):
            dt = torch.full((state.hip_position.shape[0],), float(dt), device=state.hip_position.device)
        return compiled(state, target, dt, hidden, noise, **kwargs)
    return step
