"""How well a grounding matches the truth: grid overlap, mIoU, label accuracy, segmentation."""

from __future__ import annotations

import numpy as np

from modeground.spec import plan_success


def mode_overlap(predicted: np.ndarray, true: np.ndarray) -> float:
    """Fraction of grid points whose predicted mode equals the true one. ``(M,)`` int each."""
    return float((predicted == true).mean())


def predicted_success(modes: np.ndarray, feasibility: np.ndarray, lengths: np.ndarray | None = None) -> np.ndarray:
    """``modes: (N, T) int`` -> ``(N,) bool``: starts in mode 0, ends in mode K-1 and uses
    only transitions that ``feasibility: (K, K)`` marks 0."""
    return plan_success(modes, feasibility == 0, lengths)


def label_accuracy(modes: np.ndarray, success: np.ndarray, feasibility: np.ndarray,
                   lengths: np.ndarray | None = None) -> float:
    """Agreement of the predicted-mode success rule with the oracle labels ``success: (N,)``."""
    return float((predicted_success(modes, feasibility, lengths) == success).mean())


def balanced_accuracy(success: np.ndarray, predicted: np.ndarray) -> float:
    """The mean of the hit rates on the successes and on the failures of ``success: (N,)
    bool`` by ``predicted: (N,) bool``, over the outcomes present (scikit-learn's
    ``balanced_accuracy_score``, without its warning when one outcome is absent, as in
    a training set of demonstrations alone)."""
    success = np.asarray(success, bool)
    hit = np.asarray(predicted, bool) == success
    return float(np.mean([hit[success == outcome].mean() for outcome in (False, True) if (success == outcome).any()]))


def segment_boundaries(modes: np.ndarray) -> list[tuple[int, int, int]]:
    """``modes: (T,) int`` -> runs ``(mode, start, stop)`` of constant mode, stop exclusive."""
    change = np.flatnonzero(np.diff(modes)) + 1
    starts = np.concatenate([[0], change])
    stops = np.concatenate([change, [len(modes)]])
    return [(int(modes[a]), int(a), int(b)) for a, b in zip(starts, stops)]


def mode_accuracy(predicted: np.ndarray, true: np.ndarray, lengths: np.ndarray) -> float:
    """Per-sample accuracy over the valid steps: ``predicted, true: (N, T) int``, ``lengths: (N,)``."""
    mask = np.arange(predicted.shape[1])[None, :] < np.asarray(lengths)[:, None]
    return float((predicted == true)[mask].mean())


def wilson_interval(successes: int, trials: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of a success rate (95 % by default); ``(0, 1)`` for no trials."""
    if trials == 0:
        return 0.0, 1.0
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z * np.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / (1 + z * z / trials)
    return float(max(0.0, centre - half)), float(min(1.0, centre + half))
