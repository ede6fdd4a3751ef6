"""Reproducible torch builds: the same seed gives the same MVAE and graph on any thread count.

A CPU reduction split over another number of threads sums in another order, and a few rounding
differences are enough for the edge selection to pick other edges. The embedding's trainers run
inside ``reproducible_torch``: a fixed thread count and torch's deterministic algorithms (restored
on exit), with explicit ``torch.Generator`` objects for every random draw of training and a forked,
seeded global generator for the modules' initialisation (so the caller's random state is untouched).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch

#: torch CPU threads of every MVAE and graph build; part of what makes a build reproducible.
BUILD_THREADS = 1


@contextlib.contextmanager
def reproducible_torch(seed: int, threads: int = BUILD_THREADS) -> Iterator[None]:
    """Run the body on ``threads`` torch threads with deterministic algorithms and the global CPU
    generator seeded with ``seed``; the thread count, the algorithm setting and the global random
    state are restored afterwards."""
    old_threads = torch.get_num_threads()
    old_deterministic = torch.are_deterministic_algorithms_enabled()
    old_warn_only = torch.is_deterministic_algorithms_warn_only_enabled()
    torch.set_num_threads(threads)
    # warn_only: an op without a deterministic kernel (on CUDA) warns instead of stopping the build
    torch.use_deterministic_algorithms(True, warn_only=True)
    try:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            yield
    finally:
        torch.set_num_threads(old_threads)
        torch.use_deterministic_algorithms(old_deterministic, warn_only=old_warn_only)


def seeded_generator(seed: int, device: str | torch.device = "cpu") -> torch.Generator:
    """A torch generator on ``device`` seeded with ``seed``."""
    return torch.Generator(device=device).manual_seed(seed)
