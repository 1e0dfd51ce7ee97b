"""Where to aim the 2D task's replays, found from the classifier alone (no ground truth):
its learned boundaries on the evaluation grid, the points that boundary probes
(``perturb.perturb_probe``) jump to, and the grid points it is unsure of, where active
sampling's detours go (:func:`uncertain_points`)."""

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


def uncertain_points(points: np.ndarray, weights: np.ndarray, rng: np.random.Generator, n: int,
                     spacing: np.ndarray) -> np.ndarray:
    """``n`` points drawn from the grid ``points: (P, D)`` with probabilities in proportion to
    ``weights: (P,)`` (uniformly where every weight is 0), each moved uniformly within its
    grid cell (``spacing: (D,)``) -> ``(n, D)``."""
    weights = np.clip(np.asarray(weights, np.float64), 0.0, None)
    p = weights / weights.sum() if weights.sum() > 0 else None
    pick = rng.choice(len(points), size=n, p=p)
    return points[pick] + (rng.random((n, points.shape[1])) - 0.5) * spacing
