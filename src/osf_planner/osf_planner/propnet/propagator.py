"""Edge and node propagators (appendix section 4), applied for 3 steps as in PropNet [6]:
effects travel one edge per step, so a push reaches an object through another within one
action."""

from __future__ import annotations

import torch
from torch import nn


class EdgePropagator(nn.Module):
    """An edge's effect from its code and both ends' current effects: Linear 128 + LeakyReLU."""

    def __init__(self, hidden: int = 128):
        super().__init__()
        self.linear = nn.Linear(3 * hidden, hidden)
        self.act = nn.LeakyReLU()

    def forward(self, edge_code, node_effect, receivers, senders) -> torch.Tensor:
        return self.act(self.linear(torch.cat(
            [edge_code, node_effect[receivers], node_effect[senders]], -1)))


class NodePropagator(nn.Module):
    """A node's effect from its code and the sum of incoming edge effects: Linear 128, a
    residual connection to its previous effect, then LeakyReLU."""

    def __init__(self, hidden: int = 128):
        super().__init__()
        self.linear = nn.Linear(2 * hidden, hidden)
        self.act = nn.LeakyReLU()

    def forward(self, node_code, node_effect, edge_effect, receivers) -> torch.Tensor:
        incoming = torch.zeros_like(node_effect).index_add_(0, receivers, edge_effect)
        return self.act(self.linear(torch.cat([node_code, incoming], -1)) + node_effect)
