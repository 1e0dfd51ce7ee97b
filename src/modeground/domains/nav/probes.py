"""Where the 2D task's learned boundaries lie on the evaluation grid: the points that
boundary probes (``perturb.perturb_probe``) jump to, found from the classifier's own
predictions (no ground truth)."""

from __future__ import annotations

import numpy as np


def _other_mode(predicted: np.ndarray) -> np.ndarray:
    """``predicted: (R, C) int`` -> ``(R, C) int``: the mode of a 4-neighbour of another mode
    (the first of above, below, left, right), or -1 where every neighbour agrees."""
    padded = np.pad(predicted, 1, constant_values=-1)  # -1: no neighbour beyond the grid
    other = np.full(predicted.shape, -1)
    for neighbour in (padded[:-2, 1:-1], padded[2:, 1:-1], padded[1:-1, :-2], padded[1:-1, 2:]):
        other = np.where((other < 0) & (neighbour >= 0) & (neighbour != predicted), neighbour, other)
    return other


def boundary_points(predicted: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``predicted: (R, C) int`` modes on a grid, ``points: (R*C, D)`` its states in the same
    (row-major) order -> ``(P, D)``: the states with a 4-neighbour of another mode."""
    return points[(_other_mode(predicted) >= 0).ravel()]


def boundary_sides(predicted: np.ndarray) -> np.ndarray:
    """``predicted: (R, C) int`` -> ``(P, 2) int``: for each cell of :func:`boundary_points`,
    in the same order, its mode and that of a 4-neighbour of another mode."""
    other = _other_mode(predicted)
    edge = other >= 0
    return np.stack([predicted[edge], other[edge]], axis=1)
