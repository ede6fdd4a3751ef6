"""The kernels' boundary: accept torch tensors or Warp arrays, hand back the same kind, zero-copy.

Every public kernel function takes torch tensors or Warp arrays. Torch tensors become Warp views of the
same memory (`wp.from_torch`); a tensor of another dtype, or not contiguous, is copied once (inputs
only: an `out=` array must already be right). Results come back as torch tensors (views through
`wp.to_torch`) when any array argument was a torch tensor, else as Warp arrays. The device is the one
the arrays live on; all arrays of one call must share it.
"""

from __future__ import annotations

from typing import Any, Union

import torch
import warp as wp

ArrayLike = Union[torch.Tensor, wp.array]

_TORCH_DTYPE = {wp.float32: torch.float32, wp.int32: torch.int32}


def _from_torch(t: torch.Tensor, dtype: type) -> wp.array:
    # Warp starts on first use rather than on import, so that importing the kernels prints nothing
    wp.init()
    return wp.from_torch(t, dtype=dtype, requires_grad=False)


def any_torch(*arrays: Any) -> bool:
    """Whether results should be torch tensors: true when any argument is a torch tensor."""
    return any(isinstance(a, torch.Tensor) for a in arrays)


def as_warp(x: ArrayLike, dtype: type, ndim: int, name: str) -> wp.array:
    """`x` as a Warp array of scalar `dtype` (wp.float32 or wp.int32) with `ndim` dimensions."""
    if isinstance(x, torch.Tensor):
        if x.dim() != ndim:
            raise ValueError(f"{name} must have {ndim} dimensions, got shape {tuple(x.shape)}")
        x = x.detach()
        if x.dtype != _TORCH_DTYPE[dtype]:
            x = x.to(_TORCH_DTYPE[dtype])
        return _from_torch(x.contiguous(), dtype)
    if isinstance(x, wp.array):
        if x.ndim != ndim:
            raise ValueError(f"{name} must have {ndim} dimensions, got shape {x.shape}")
        if x.dtype != dtype:
            raise TypeError(f"{name} must be a Warp array of {dtype.__name__}, got {x.dtype.__name__}")
        return x
    raise TypeError(f"{name} must be a torch tensor or a Warp array, got {type(x).__name__}")


def as_warp_points(x: ArrayLike, name: str) -> wp.array:
    """Points [B, N, 3] float32 as a Warp array of wp.vec3 [B, N] over the same memory.

    Accepts a torch tensor or a float32 Warp array [B, N, 3] (its last axis contiguous), or a Warp
    array of wp.vec3 [B, N].
    """
    if isinstance(x, wp.array) and x.dtype == wp.vec3:
        if x.ndim != 2:
            raise ValueError(f"{name} must be [B, N] of wp.vec3 or [B, N, 3], got shape {x.shape}")
        return x
    if isinstance(x, torch.Tensor):
        if x.dim() != 3 or x.shape[2] != 3:
            raise ValueError(f"{name} must be [B, N, 3], got shape {tuple(x.shape)}")
        return _from_torch(x.detach().to(torch.float32).contiguous(), wp.vec3)
    arr = as_warp(x, wp.float32, 3, name)
    if arr.shape[2] != 3 or arr.strides[2] != 4:
        raise ValueError(f"{name} must be [B, N, 3] with a contiguous last axis, got shape {arr.shape}")
    # a vec3 view of the same memory; `arr` (and a copied tensor behind it) stays referenced by the view
    view = wp.array(ptr=arr.ptr, dtype=wp.vec3, shape=arr.shape[:2], strides=arr.strides[:2], device=arr.device)
    view._points_source = arr
    return view


def as_body_q(x: ArrayLike, name: str = "body_q") -> wp.array:
    """Newton's `state.body_q` as a Warp array of wp.transform [bodies].

    Accepts the Warp array itself or a torch float32 tensor whose last dimension is 7 (position xyz,
    quaternion xyzw), e.g. `wp.to_torch(state.body_q)` or a [worlds, bodies, 7] view of it.
    """
    if isinstance(x, torch.Tensor):
        if x.shape[-1] != 7:
            raise ValueError(f"{name} as a tensor must end in 7 (position, quaternion xyzw), got {tuple(x.shape)}")
        x = x.detach().to(torch.float32).reshape(-1, 7).contiguous()
        return _from_torch(x, wp.transform)
    if isinstance(x, wp.array):
        if x.ndim != 1 or x.dtype != wp.transform:
            raise TypeError(f"{name} must be a 1-d Warp array of wp.transform, got {x.dtype.__name__} {x.shape}")
        return x
    raise TypeError(f"{name} must be a torch tensor or a Warp array, got {type(x).__name__}")


def output_array(
    out: ArrayLike | None, shape: tuple[int, ...], device: wp.context.Device, name: str
) -> wp.array:
    """The float32 Warp array a kernel writes: a view of `out` if given (checked), else a new one.

    New arrays are `wp.empty`: the kernels write every element, so nothing needs zeroing.
    """
    if out is None:
        return wp.empty(shape, dtype=wp.float32, device=device)
    if isinstance(out, torch.Tensor):
        if out.dtype != torch.float32 or not out.is_contiguous():
            raise ValueError(f"{name} must be a contiguous float32 tensor")
    arr = as_warp(out, wp.float32, len(shape), name)
    if tuple(arr.shape) != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}, got {tuple(arr.shape)}")
    if arr.device != device:
        raise ValueError(f"{name} is on {arr.device}, the inputs on {device}")
    return arr


def check_same_device(arrays: dict[str, wp.array]) -> wp.context.Device:
    """The one device all `arrays` live on; names the first array that differs."""
    names = list(arrays)
    device = arrays[names[0]].device
    for n in names[1:]:
        if arrays[n].device != device:
            raise ValueError(f"{n} is on {arrays[n].device}, {names[0]} on {device}: pass all arrays on one device")
    return device


def returned(arr: wp.array, given: ArrayLike | None, as_torch: bool) -> ArrayLike:
    """What a function hands back for an output: the caller's own `out` object, else a view of `arr`."""
    if given is not None:
        return given
    return wp.to_torch(arr, requires_grad=False) if as_torch else arr
