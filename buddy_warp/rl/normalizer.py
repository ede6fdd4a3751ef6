"""Running mean / standard deviation of observations, saved in checkpoints with the policy.

Statistics are merged batch by batch with the parallel-variance formula (Chan et al.), in float64,
so the result equals the mean and variance of every sample seen so far. Under data-parallel training
each rank's batch sums are all-reduced first, so every rank keeps identical statistics.
"""

from __future__ import annotations

import torch
import torch.distributed as dist
from torch import nn


class RunningNormalizer(nn.Module):
    """Normalise ``x [..., dim]`` to zero mean, unit variance by running statistics.

    ``mean``, ``var`` and ``count`` are buffers: they live in ``state_dict`` and travel with the model.
    ``epsilon`` is added to the variance: it floors the divisor at ``sqrt(epsilon)`` (0.01), so an
    input that barely varied so far (a constant, a rarely changing flag) is not blown up to the clip
    by its first change, which would make the policy's output jump under a tiny weight update.
    """

    def __init__(self, dim: int, epsilon: float = 1e-4, clip: float = 10.0) -> None:
        super().__init__()
        self.dim = dim
        self.epsilon = epsilon
        self.clip = clip
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Merge a batch ``x [n, dim]`` (all ranks' batches when distributed) into the statistics."""
        x = x.reshape(-1, self.dim).to(torch.float64)
        sums = torch.cat([x.new_tensor([x.shape[0]]), x.sum(0)])
        if dist.is_available() and dist.is_initialized():
            dist.all_reduce(sums)
        n = sums[0]
        if n == 0:
            return
        batch_mean = sums[1:] / n
        centred = ((x - batch_mean) ** 2).sum(0)
        if dist.is_available() and dist.is_initialized():
            dist.all_reduce(centred)
        batch_var = centred / n
        total = self.count + n
        delta = batch_mean - self.mean
        self.mean += delta * n / total
        # population variance of the union: both parts' squared deviations plus the shift between them
        m2 = self.var * self.count + batch_var * n + delta**2 * self.count * n / total
        self.var.copy_(m2 / total)
        self.count.copy_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x [..., dim]`` -> normalised and clipped to ``[-clip, clip]``, in x's dtype."""
        std = torch.sqrt(self.var + self.epsilon).to(x.dtype)
        return torch.clamp((x - self.mean.to(x.dtype)) / std, -self.clip, self.clip)
