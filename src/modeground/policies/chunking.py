"""Action chunks: a policy that predicts the next H commands at every step, and plays the
average of what its recent predictions said about the current step (temporal ensembling,
as in ACT, Zhao et al. 2023).

Why: a scripted or human demonstrator keeps state a single observation does not show
(how long the gripper has been closing, the height it chose for this demonstration), so a
policy of the current state alone averages steps that look alike and act differently,
and drifts where no demonstration went. A chunk is trained on what the demonstrator did
next over H steps, which carries that timing; averaging the overlapping chunks keeps the
played commands smooth, and each step's new prediction still reacts to the state.
"""

from __future__ import annotations

import numpy as np


def action_chunks(actions: np.ndarray, horizon: int) -> np.ndarray:
    """``actions: (T, A)`` -> ``(T, horizon * A)``: row t holds actions t .. t + horizon - 1,
    the last action repeated past the end of the demonstration."""
    steps = len(actions)
    index = np.minimum(np.arange(steps)[:, None] + np.arange(horizon)[None, :], steps - 1)
    return actions[index].reshape(steps, -1)


class ChunkEnsemble:
    """Per episode, the chunks predicted over the last ``horizon`` steps; the command of a
    step is their weighted mean at that step, weight ``exp(-decay * age)`` (age 0: the chunk
    predicted now), so ``decay`` 0 weighs them equally and a large one plays the newest.
    With ``horizon`` 1 the command is the prediction itself, unchanged (the next-command BC)."""

    def __init__(self, episodes: int, horizon: int, action_dim: int, decay: float):
        self.horizon, self.action_dim = horizon, action_dim
        self.weights = np.exp(-decay * np.arange(horizon))
        # chunks[e, age]: the chunk predicted ``age`` steps ago; its entry ``age`` is this step's
        self.chunks = np.zeros((episodes, horizon, horizon, action_dim))
        self.filled = np.zeros((episodes, horizon), dtype=bool)

    def clear(self, episode: int) -> None:
        """Forget episode's chunks (its policy changed: their commands are another's)."""
        self.filled[episode] = False

    def play(self, index: np.ndarray, predicted: np.ndarray) -> np.ndarray:
        """``predicted: (N, horizon * A)`` the new chunks of episodes ``index`` -> ``(N, A)``
        this step's commands; each call is one step of those episodes."""
        h, a = self.horizon, self.action_dim
        if h == 1:
            return predicted
        self.chunks[index] = np.roll(self.chunks[index], 1, axis=1)
        self.filled[index] = np.roll(self.filled[index], 1, axis=1)
        self.chunks[index, 0] = predicted.reshape(len(index), h, a)
        self.filled[index, 0] = True
        ages = np.arange(h)
        current = self.chunks[index][:, ages, ages]  # (N, h, a): what each age's chunk says of this step
        weights = self.weights[None] * self.filled[index]
        return (weights[..., None] * current).sum(axis=1) / weights.sum(axis=1, keepdims=True)
