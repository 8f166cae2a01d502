"""Many tiny MLPs evaluated in one grouped call (KiloNeRF's multi-network).

Every network has the same shape; their weights are stacked along a leading "network" axis.
Samples arrive with the index of the network that owns them. They are sorted by network and cut
into fixed-size blocks, each block owned by one network, so a layer is a single batched matmul of
(blocks, block, in) by the blocks' gathered (in, out) weights. Padding is at most one block per
network in use, whatever the spread of samples over networks. Padded slots hold a copy of sample
0: a row of a batched matmul depends only on itself, and padded rows are never unpacked.
"""

from __future__ import annotations

import math

import torch
from torch import nn


class Blocks:
    """The grouping of N samples into blocks of ``block`` samples, each of a single network."""

    def __init__(self, owner: torch.Tensor, networks: int, block: int):
        n = owner.numel()
        self.n = n
        self.order = torch.argsort(owner, stable=True)
        counts = torch.bincount(owner, minlength=networks)
        blocks_per_net = (counts + block - 1) // block
        first_block = torch.cumsum(blocks_per_net, 0) - blocks_per_net
        self.num_blocks = int(blocks_per_net.sum())
        sorted_owner = owner.index_select(0, self.order)
        start = torch.cumsum(counts, 0) - counts
        rank = torch.arange(n, device=owner.device) - start.index_select(0, sorted_owner)
        block_of = first_block.index_select(0, sorted_owner) + rank // block
        flat = block_of * block + rank % block         # each sorted sample's padded slot
        slots = self.num_blocks * block
        # Both moves are gathers (index_select, several times faster on CPU than indexing
        # with a tensor or scattering): pack reads each slot's sample, padding reads sample 0.
        self.source = torch.zeros((slots,), dtype=torch.long, device=owner.device)
        self.source[flat] = self.order
        self.slot = torch.empty_like(self.order)
        self.slot[self.order] = flat
        self.block_net = torch.repeat_interleave(
            torch.arange(networks, device=owner.device), blocks_per_net)
        self.block = block

    def pack(self, x: torch.Tensor) -> torch.Tensor:
        """(N, D) in sample order -> (blocks, block, D)."""
        return x.index_select(0, self.source).reshape(self.num_blocks, self.block, -1)

    def unpack(self, y: torch.Tensor) -> torch.Tensor:
        """(blocks, block, D) -> (N, D) in sample order."""
        return y.reshape(-1, y.shape[-1]).index_select(0, self.slot)


class GroupedLinear(nn.Module):
    """``networks`` independent linear layers of the same shape."""

    def __init__(self, networks: int, fan_in: int, fan_out: int):
        super().__init__()
        bound = 1.0 / math.sqrt(fan_in)
        self.weight = nn.Parameter(torch.empty(networks, fan_in, fan_out).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(networks, 1, fan_out).uniform_(-bound, bound))

    def forward(self, x: torch.Tensor, blocks: Blocks) -> torch.Tensor:
        """x: (blocks, block, fan_in) -> (blocks, block, fan_out)."""
        return grouped_linear(x, self.weight, self.bias, blocks)


def grouped_linear(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor,
                   blocks: Blocks) -> torch.Tensor:
    """Each block of x (blocks, block, fan_in) through its network's weight (networks, fan_in,
    fan_out) and bias (networks, 1, fan_out)."""
    net = blocks.block_net
    return torch.baddbmm(bias.index_select(0, net), x, weight.index_select(0, net))
