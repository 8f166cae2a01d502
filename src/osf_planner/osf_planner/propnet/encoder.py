"""Node and edge encoders (appendix section 4): three-layer MLPs, hidden [128, 128], LeakyReLU
after every layer."""

from __future__ import annotations

import torch
from torch import nn


def mlp(sizes: list[int], last_activation: bool) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2 or last_activation:
            layers.append(nn.LeakyReLU())
    return nn.Sequential(*layers)


class NodeEncoder(nn.Module):
    """A node's (normalised) input to its code."""

    def __init__(self, inputs: int, hidden: int = 128):
        super().__init__()
        self.net = mlp([inputs, hidden, hidden, hidden], last_activation=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class EdgeEncoder(nn.Module):
    """A relation's code from its receiver's and sender's inputs and their offset.

    Its first layer is linear in the concatenation [x_i, x_j, p_i - p_j], so it is computed per
    node and per pair of offsets and only summed per edge: the same function, far fewer FLOPs
    when MPPI evaluates 800 scenes at once."""

    def __init__(self, inputs: int, hidden: int = 128, offset_dims: int = 3):
        super().__init__()
        self.receiver = nn.Linear(inputs, hidden)
        self.sender = nn.Linear(inputs, hidden, bias=False)
        self.offset = nn.Linear(offset_dims, hidden, bias=False)
        self.rest = nn.Sequential(nn.LeakyReLU(), *mlp([hidden, hidden, hidden],
                                                       last_activation=True))

    def forward(self, x: torch.Tensor, offsets: torch.Tensor, receivers: torch.Tensor,
                senders: torch.Tensor) -> torch.Tensor:
        """x (S, F) node inputs over all scenes, offsets (E, 3), receivers/senders (E,) node
        indices into x -> (E, hidden)."""
        first = (self.receiver(x).index_select(0, receivers)
                 + self.sender(x).index_select(0, senders) + self.offset(offsets))
        return self.rest(first)
