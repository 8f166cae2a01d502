"""Frequency (positional) encoding of positions and directions, as in NeRF and KiloNeRF."""

from __future__ import annotations

import math

import torch


def frequency_encoding(x: torch.Tensor, frequencies: int) -> torch.Tensor:
    """[x, sin(2^k pi x_d) for k, d, cos(2^k pi x_d) for k, d] along the last axis.

    The sines and then the cosines, each block contiguous: interleaving them per frequency (the
    order of the model files, ``file_order``) made assembling the encoding cost 3x computing it."""
    if frequencies == 0:
        return x
    scales = (2.0 ** torch.arange(frequencies, dtype=x.dtype, device=x.device)) * math.pi
    angles = (x[..., None, :] * scales[:, None]).flatten(-2)      # (..., F * D), k-major
    return torch.cat([x, torch.sin(angles), torch.cos(angles)], dim=-1)


def encoded_size(dims: int, frequencies: int) -> int:
    return dims * (1 + 2 * frequencies)


def file_order(dims: int, frequencies: int) -> torch.Tensor:
    """Index into ``frequency_encoding``'s columns giving the order model files keep: x, then per
    frequency k its sines and cosines, [x, sin_k, cos_k for k < frequencies]."""
    order = list(range(dims))
    for k in range(frequencies):
        sines = dims + k * dims
        order += [*range(sines, sines + dims),
                  *range(sines + frequencies * dims, sines + (frequencies + 1) * dims)]
    return torch.tensor(order)
