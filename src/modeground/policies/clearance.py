"""How far a state is from modes the plan does not let the agent enter next, by the
classifier: one classifier pass over a grid, then distance transforms."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import distance_transform_edt


class ClearanceMaps:
    """``maps(modes, points)``: for an agent in mode ``modes[...]`` at ``points[..., :]``,
    the distance to the nearest grid state the classifier assigns to a mode outside
    ``allowed[mode]`` (negative inside such a mode, so there is a way out of it too).
    ``allowed: (K, K) bool``; the grid spans ``bounds`` at ``resolution``."""

    def __init__(self, classifier, bounds: np.ndarray, allowed: np.ndarray, resolution: float = 0.05):
        self.low, self.resolution = bounds[:, 0].astype(np.float32), resolution
        xs = np.arange(bounds[0, 0], bounds[0, 1] + resolution / 2, resolution)
        ys = np.arange(bounds[1, 0], bounds[1, 1] + resolution / 2, resolution)
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        grid = classifier.predict(np.stack([gx, gy], axis=-1).astype(np.float32))
        self.distance = np.stack([_signed_distance(~row[grid], resolution) for row in allowed])

    def __call__(self, modes: np.ndarray, points: np.ndarray) -> np.ndarray:
        cells = np.rint((np.asarray(points) - self.low) / self.resolution).astype(np.int64)
        i = np.clip(cells[..., 0], 0, self.distance.shape[1] - 1)
        j = np.clip(cells[..., 1], 0, self.distance.shape[2] - 1)
        return self.distance[np.broadcast_to(modes, i.shape), i, j]


def _signed_distance(forbidden: np.ndarray, resolution: float) -> np.ndarray:
    if not forbidden.any():
        return np.full(forbidden.shape, np.inf)
    if forbidden.all():
        return np.full(forbidden.shape, -np.inf)
    return (distance_transform_edt(~forbidden) - distance_transform_edt(forbidden)) * resolution
