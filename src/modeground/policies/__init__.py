"""The method side of mode-conditioned policies: BC, GLiDE+BC (per-mode BC with
pseudo-attractors), GLiDE+Planning, the guard and the mode monitor. A domain adapts them
to its states and actions (:class:`~modeground.policies.space.StepSpace`) and runs them in
its own environment (2D navigation: ``domains/nav/rollout.py``)."""

from __future__ import annotations

from typing import Protocol

import numpy as np


class Policy(Protocol):
    name: str

    def reset(self, members: np.ndarray, states: np.ndarray) -> None:
        """New episodes from ``states: (E, D)``; episode e uses training seed ``members[e]``."""

    def act(self, index: np.ndarray, states: np.ndarray) -> np.ndarray:
        """Actions ``(M, D)`` for the running episodes ``index`` at ``states: (M, D)``."""
