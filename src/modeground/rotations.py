"""Features that are rotations: unit quaternions, named ``<name>_quat[0]`` .. ``[3]`` as
robosuite, robomimic and Meta-World name them. q and -q are one rotation, so a change of
rotation is taken on a sign-continuous path (what the dynamics loss reads)."""

from __future__ import annotations

import re

import numpy as np


def continuous_quaternions(quats: np.ndarray) -> np.ndarray:
    """``quats: (N, T, 4)`` -> the same rotations, each step's sign the one nearest the
    step before (the first step's kept as it is written), so no step jumps from q to -q."""
    pair_signs = np.where((quats[:, 1:] * quats[:, :-1]).sum(-1, keepdims=True) < 0, -1.0, 1.0)
    signs = np.concatenate([np.ones_like(pair_signs[:, :1]), np.cumprod(pair_signs, axis=1)], axis=1)
    return (quats * signs).astype(quats.dtype)


def quaternion_columns(feature_names: tuple[str, ...]) -> list[list[int]]:
    """The column indices of each quaternion feature, ``<name>_quat[0]`` to ``[3]`` in
    order, as robosuite and robomimic name them."""
    groups = {}
    for column, name in enumerate(feature_names):
        match = re.fullmatch(r"(.+_quat)\[([0-3])\]", name)
        if match:
            groups.setdefault(match.group(1), {})[int(match.group(2))] = column
    return [[parts[i] for i in range(4)] for parts in groups.values() if len(parts) == 4]
