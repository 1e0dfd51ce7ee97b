"""Batched MLPs: H independent networks evaluated as one batched matmul per layer, so
that ten hypotheses, seeds or per-mode policies cost little more than one on a CPU."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn


def batched_layers(sizes: tuple[int, ...], members: int, seed: int) -> tuple[nn.ParameterList, nn.ParameterList]:
    """Weights ``(H, fan_in, fan_out)`` and biases ``(H, 1, fan_out)`` per layer, with
    PyTorch's ``nn.Linear`` initialisation drawn from ``seed``."""
    generator = torch.Generator().manual_seed(seed)
    weights, biases = nn.ParameterList(), nn.ParameterList()
    for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
        bound = 1.0 / np.sqrt(fan_in)
        weights.append(nn.Parameter((torch.rand(members, fan_in, fan_out, generator=generator) * 2 - 1) * bound))
        biases.append(nn.Parameter((torch.rand(members, 1, fan_out, generator=generator) * 2 - 1) * bound))
    return weights, biases


def batched_forward(x: torch.Tensor, weights: nn.ParameterList, biases: nn.ParameterList) -> torch.Tensor:
    """``x: (H, N, D_in)`` -> ``(H, N, D_out)``, ReLU between layers."""
    last = len(weights) - 1
    for i, (w, b) in enumerate(zip(weights, biases)):
        x = torch.baddbmm(b, x, w)
        if i < last:
            x = torch.relu_(x)  # in place: baddbmm's output is not needed for its backward
    return x


def pick_device() -> torch.device:
    """CUDA when there is one, else the CPU: where training runs unless told otherwise."""
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")
