"""Node predictor (appendix section 4): two layers, hidden 128, one LeakyReLU between them.
It predicts each object's normalised motion over one action: position change (3) and rotation
change as a rotation vector in the table frame (3)."""

from __future__ import annotations

import torch
from torch import nn

MOTION_DIMS = 6


class NodePredictor(nn.Module):
    def __init__(self, hidden: int = 128, outputs: int = MOTION_DIMS):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(hidden, hidden), nn.LeakyReLU(),
                                 nn.Linear(hidden, outputs))

    def forward(self, effect: torch.Tensor) -> torch.Tensor:
        return self.net(effect)
