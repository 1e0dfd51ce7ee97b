"""How well a grounding matches the 2D task's ground truth on its evaluation grid."""

from __future__ import annotations

import numpy as np


def mode_miou(predicted: np.ndarray, true: np.ndarray, num_modes: int) -> float:
    """Mean intersection-over-union over the polygon modes 1..K-1 (free space excluded,
    since predicting it everywhere already scores a high overlap)."""
    ious = []
    for k in range(1, num_modes):
        p, t = predicted == k, true == k
        union = (p | t).sum()
        ious.append((p & t).sum() / union if union else 1.0)
    return float(np.mean(ious))
