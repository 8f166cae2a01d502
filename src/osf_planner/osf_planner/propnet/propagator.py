"""Edge and node propagators (appendix section 4), applied for 3 steps as in PropNet [6]:
effects travel one edge per step, so a push reaches an object through another within one
action.

Each propagator's layer is linear in a concatenation of its inputs, so it is applied as the sum
of one product per input: the parts fed by the codes, which stay the same over the steps, are
computed once (``fixed``), and the edge layer's parts fed by the node effects are computed per
node and gathered per edge (``index_select``: 2.5-7x faster on this CPU than indexing with a
tensor). The same functions and weights as the concatenated layers, with no concatenation and
fewer FLOPs: the codes' products once per action instead of once per step, and the effects'
products per node instead of per edge."""

from __future__ import annotations

import torch
from torch import nn


def _part(x: torch.Tensor, linear: nn.Linear, start: int, stop: int) -> torch.Tensor:
    """x times the input columns start:stop of ``linear``'s weight, no bias (a matmul on the
    strided slice: measured faster here than F.linear on it)."""
    return x @ linear.weight[:, start:stop].t()


class EdgePropagator(nn.Module):
    """An edge's effect from its code and both ends' current effects: Linear 128 + LeakyReLU
    over [code, receiver's effect, sender's effect]."""

    def __init__(self, hidden: int = 128):
        super().__init__()
        self.hidden = hidden
        self.linear = nn.Linear(3 * hidden, hidden)
        self.act = nn.LeakyReLU()

    def fixed(self, edge_code: torch.Tensor) -> torch.Tensor:
        """The code's part of the layer, bias included: (E, hidden)."""
        return _part(edge_code, self.linear, 0, self.hidden) + self.linear.bias

    def forward(self, fixed, node_effect, receivers, senders) -> torch.Tensor:
        """``fixed`` from ``fixed(edge_code)``; node_effect (V, hidden) or None for the
        first step's zeros."""
        if node_effect is None:
            return self.act(fixed)
        h = self.hidden
        receiver = _part(node_effect, self.linear, h, 2 * h).index_select(0, receivers)
        sender = _part(node_effect, self.linear, 2 * h, 3 * h).index_select(0, senders)
        return self.act(fixed + receiver + sender)


class NodePropagator(nn.Module):
    """A node's effect from its code and the sum of incoming edge effects: Linear 128 over
    [code, incoming], a residual connection to its previous effect, then LeakyReLU."""

    def __init__(self, hidden: int = 128):
        super().__init__()
        self.hidden = hidden
        self.linear = nn.Linear(2 * hidden, hidden)
        self.act = nn.LeakyReLU()

    def fixed(self, node_code: torch.Tensor) -> torch.Tensor:
        """The code's part of the layer, bias included: (V, hidden)."""
        return _part(node_code, self.linear, 0, self.hidden) + self.linear.bias

    def forward(self, fixed, node_effect, edge_effect, receivers) -> torch.Tensor:
        """node_effect (V, hidden) or None for the first step's zeros."""
        incoming = torch.zeros_like(fixed).index_add_(0, receivers, edge_effect)
        out = fixed + _part(incoming, self.linear, self.hidden, 2 * self.hidden)
        return self.act(out if node_effect is None else out + node_effect)
