"""The pieces the SMA's estimators are built from: M perceptrons (or M affine maps) evaluated as
one batched torch module, per-column standardisation, and the input check the estimators share.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn


class BatchedMaps(nn.Module):
    """M one-hidden-layer perceptrons evaluated together: (n, d_in) -> (M, n, d_out)."""

    def __init__(
        self,
        n_maps: int,
        n_inputs: int,
        n_hidden: int,
        n_outputs: int,
        generator: torch.Generator,
        init_scale: float = 1.0,
    ):
        super().__init__()
        # Hidden pre-activations of standardised inputs have standard deviation about 2 * init_scale,
        # so a larger init_scale starts with steeper sigmoids whose steps spread over the inputs.
        scale_in, scale_hidden = 2.0 * init_scale / math.sqrt(n_inputs), 1.0 / math.sqrt(n_hidden)
        self.w_in = nn.Parameter(
            torch.randn(n_maps, n_inputs, n_hidden, generator=generator, dtype=torch.float64) * scale_in
        )
        self.b_in = nn.Parameter(
            torch.randn(n_maps, 1, n_hidden, generator=generator, dtype=torch.float64) * init_scale
        )
        self.w_out = nn.Parameter(
            torch.randn(n_maps, n_hidden, n_outputs, generator=generator, dtype=torch.float64) * scale_hidden
        )
        self.b_out = nn.Parameter(torch.zeros(n_maps, 1, n_outputs, dtype=torch.float64))

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        hidden = torch.sigmoid(torch.einsum("ni,mih->mnh", inputs, self.w_in) + self.b_in)
        return torch.bmm(hidden, self.w_out) + self.b_out

    def weight_penalty(self) -> torch.Tensor:
        """The sum of the squared weights (not biases), which weight decay multiplies."""
        return (self.w_in**2).sum() + (self.w_out**2).sum()


class LinearMaps(nn.Module):
    """M affine maps evaluated together: (n, d_in) -> (M, n, d_out); case (1)'s conditionals."""

    def __init__(self, weight: np.ndarray, bias: np.ndarray):
        super().__init__()
        self.weight = nn.Parameter(torch.as_tensor(weight, dtype=torch.float64))  # (M, d_in, d_out)
        self.bias = nn.Parameter(torch.as_tensor(bias, dtype=torch.float64))  # (M, 1, d_out)

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        return torch.einsum("ni,mio->mno", inputs, self.weight) + self.bias


@dataclass
class Standardiser:
    """Per-column standardisation: (data - mean) / scale, a zero scale taken as 1."""

    mean: np.ndarray
    scale: np.ndarray

    @classmethod
    def fit(cls, data: np.ndarray) -> Standardiser:
        scale = data.std(axis=0)
        return cls(data.mean(axis=0), np.where(scale > 1e-12, scale, 1.0))

    def forward(self, data: np.ndarray) -> np.ndarray:
        return (data - self.mean) / self.scale

    def inverse(self, data: np.ndarray) -> np.ndarray:
        return data * self.scale + self.mean


def as_2d(name: str, array: np.ndarray) -> np.ndarray:
    """A finite (n, d) float64 array from an (n, d) or (n,) one; ValueError naming ``name`` otherwise."""
    array = np.asarray(array, dtype=np.float64)
    if array.ndim == 1:
        array = array[:, None]
    if array.ndim != 2 or array.shape[0] == 0:
        raise ValueError(f"expected {name} as an (n, d) array with n >= 1, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"expected finite {name}, got NaN or infinity")
    return array
