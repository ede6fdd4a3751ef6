"""CUDA-graph capture of a step function: run a few times eagerly, captured once, then replayed.

The environment's step (physics substeps, reward, observations, resets of finished worlds) is some
hundred torch and Warp launches per policy step; launched one by one from Python, the launch
overhead, not the GPU, sets the rate at a few thousand worlds. ``StepGraph`` captures such a
function into one torch CUDA graph, with Warp's launches joined to the same capture (Warp on
torch's capture stream and told of the capture, ``wp.ScopedCapture(external=True)``, as Warp's
torch interop prescribes), and replays it.

On the CPU a ``StepGraph`` just calls the function: the same code runs uncaptured.

The contract of a captured function, which ``InteractionEnv`` keeps on every device (so the CPU
tests pin it): no host synchronisation (no ``.item()``, ``.cpu()``, tensor from a Python list or
data-dependent shape), inputs are tensors updated in place between calls, no random draws (draw
them into an input tensor before the call), and the outputs are the same tensor objects after every
replay, overwritten: a caller that keeps a step's values copies them.
"""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Callable, Iterator
from typing import Any

import torch
import warp as wp

from buddy_warp.errors import BuddyError

#: eager calls before the capture: Warp modules load and torch's allocator settles on the shapes
WARMUP_CALLS = 2


def is_cuda(device: str) -> bool:
    return str(device).startswith("cuda")


@contextlib.contextmanager
def torch_stream(device: str) -> Iterator[None]:
    """On CUDA, Warp launches go to torch's current stream (so torch and Warp work stay ordered
    without synchronising); on the CPU nothing changes."""
    if not is_cuda(device):
        yield
        return
    with wp.ScopedStream(wp.stream_from_torch(torch.cuda.current_stream(torch.device(device))), sync_enter=False):
        yield


class StepGraph:
    """``fn()`` (no arguments; inputs in tensors it reads) as a replayed CUDA graph on ``device``
    when ``enabled`` (the default on CUDA), else called directly. Calling returns ``fn``'s outputs:
    after the capture, the same objects every call, overwritten by each replay."""

    def __init__(self, fn: Callable[[], Any], device: str, enabled: bool | None = None) -> None:
        if enabled is None:
            enabled = is_cuda(device)
        if enabled and not is_cuda(device):
            raise BuddyError(f"CUDA-graph capture needs a CUDA device, got {device!r}")
        self.fn, self.device, self.enabled = fn, str(device), bool(enabled)
        self.calls = 0
        self.graph: torch.cuda.CUDAGraph | None = None
        self.outputs: Any = None

    @property
    def captured(self) -> bool:
        return self.graph is not None

    def __call__(self) -> Any:
        if not self.enabled:
            return self.fn()
        if self.graph is None:
            if self.calls < WARMUP_CALLS:
                self.calls += 1
                with torch_stream(self.device):
                    return self.fn()
            self._capture()
        self.graph.replay()
        return self.outputs

    def _capture(self) -> None:
        device = torch.device(self.device)
        current = torch.cuda.current_stream(device)
        stream = torch.cuda.Stream(device=device)
        stream.wait_stream(current)
        graph = torch.cuda.CUDAGraph()
        # a Python object freed during the capture may free device memory the graph records
        collect = gc.isenabled()
        gc.collect()
        gc.disable()
        try:
            warp_stream = wp.stream_from_torch(stream)
            with wp.ScopedStream(warp_stream, sync_enter=False):
                with torch.cuda.graph(graph, stream=stream):
                    with wp.ScopedCapture(stream=warp_stream, external=True, capture_mode=wp.CaptureMode.GLOBAL):
                        outputs = self.fn()
        except RuntimeError as e:
            raise BuddyError(
                f"capturing the environment step as a CUDA graph failed ({e}); --no-graph runs it uncaptured"
            ) from e
        finally:
            if collect:
                gc.enable()
        current.wait_stream(stream)
        self.graph, self.outputs = graph, outputs
