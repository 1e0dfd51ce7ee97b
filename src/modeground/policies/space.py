"""The one thing mode-conditioned policies need to know of a domain: where states live and
how far one action may move them (an adapter, so that ``policies/`` imports no domain)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StepSpace:
    """Actions are state changes: ``bounds: (D, 2)`` rows ``[min, max]`` of the state box,
    and an action's norm is at most ``max_step``."""

    bounds: np.ndarray
    max_step: float

    def clip(self, actions: np.ndarray) -> np.ndarray:
        """``(..., D)`` scaled down to norm at most :attr:`max_step`."""
        norm = np.linalg.norm(actions, axis=-1, keepdims=True)
        return actions * np.minimum(1.0, self.max_step / np.maximum(norm, 1e-12))
