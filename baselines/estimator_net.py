"""The recurrent network of the learned estimator (``learned-estimator``, ``vsenvs fit-estimator``); needs torch.

Only :mod:`baselines.learned` and :mod:`agents.estimator` import this module, inside the functions that need it, so
that ``import baselines`` never imports torch.
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["EstimatorNet"]


class EstimatorNet(nn.Module):
    """A GRU over the input sequence and a linear read-out at every step.

    Args:
        input_size: D_in, the size of one step's (normalised) input.
        output_size: P, the size of the (normalised) estimate.
        hidden: the GRU's hidden size H.
        layers: the GRU's number of layers.
    """

    def __init__(self, input_size: int, output_size: int, hidden: int, layers: int) -> None:
        super().__init__()
        self.gru = nn.GRU(input_size, hidden, num_layers=layers, batch_first=True)
        self.head = nn.Linear(hidden, output_size)

    def forward(self, x: torch.Tensor, h: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """``(y (B, T, P), h (layers, B, H))`` of an input ``x (B, T, D_in)`` from the hidden state ``h`` (None:
        zeros, the start of an episode)."""
        out, h = self.gru(x, h)
        return self.head(out), h
