"""How unsure a grounding is of a state's mode: what active sampling aims replays at and
what the results and plots report beside each prediction.

- *Predictive entropy*: the entropy (nats) of the mode belief, averaged over the
  hypotheses where there are several. High where the softmax hesitates, which is near a
  boundary the training has placed; a network can be confidently wrong far from the data.
- *Disagreement*: the share of hypotheses that do not vote for the most voted mode (0 for
  one hypothesis). Independently initialised hypotheses agree where the labels pin the
  grounding down and extrapolate differently where nothing does, which is what entropy
  misses.
- *Outcome disagreement* (of a whole trajectory, query by committee): how evenly the
  hypotheses split on whether the trajectory succeeds, each judging its own mode sequence
  by the feasibility matrix. It asks about the label a replay will get, not about one
  state, so it needs the states of a replay before it is replayed
  (:meth:`~modeground.domain.Domain.foresee`).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import torch

from modeground.frames import Camera, observe
from modeground.grounding.model import ModeClassifier
from modeground.grounding.vision import ImageModeClassifier
from modeground.metrics import predicted_success

MEASURES = ("entropy", "disagreement")  # of a state; "outcome" is of a trajectory (outcome_disagreement)
Measure = Literal["entropy", "disagreement"]
Classifier = ModeClassifier | ImageModeClassifier
IMAGE_BATCH = 4096  # states rendered and classified at once by an image classifier: 50 MB of 64 x 64 images


@torch.no_grad()
def head_beliefs(model: Classifier, states: np.ndarray, camera: Camera | None = None) -> np.ndarray:
    """``states: (N, D)`` -> ``(H, N, K) float32`` each hypothesis's mode belief; an image
    classifier reads what ``camera`` observes of them (:func:`~modeground.frames.observe`)."""
    states = np.asarray(states, np.float32)
    batch = 65536 if camera is None else IMAGE_BATCH
    parts = []
    for i in range(0, len(states), batch):
        inputs = (states[i:i + batch],) if camera is None else observe(camera, states[i:i + batch])
        parts.append(model.beliefs(*(torch.from_numpy(x).to(model.device) for x in inputs)).cpu())
    return torch.cat(parts, dim=1).numpy()


def predictive_entropy(beliefs: np.ndarray) -> np.ndarray:
    """``beliefs: (H, N, K)`` -> ``(N,)`` the mean over hypotheses of each one's entropy."""
    return -(beliefs * np.log(np.clip(beliefs, 1e-12, None))).sum(-1).mean(0)


def disagreement(beliefs: np.ndarray) -> np.ndarray:
    """``beliefs: (H, N, K)`` -> ``(N,)`` the share of hypotheses outvoted by the most voted mode."""
    votes = beliefs.argmax(-1)  # (H, N)
    counts = np.stack([(votes == k).sum(0) for k in range(beliefs.shape[-1])])  # (K, N)
    return 1.0 - counts.max(0) / beliefs.shape[0]


def uncertainty(model: Classifier, states: np.ndarray, measure: Measure, camera: Camera | None = None) -> np.ndarray:
    """``states: (..., D)`` -> ``(...)`` float32 ``measure`` of ``model``'s belief (``camera``
    as for :func:`head_beliefs`)."""
    if measure not in MEASURES:
        raise ValueError(f"unknown uncertainty measure {measure!r}; expected one of {', '.join(MEASURES)}")
    states = np.asarray(states, np.float32)
    beliefs = head_beliefs(model, states.reshape(-1, states.shape[-1]), camera)
    value = predictive_entropy(beliefs) if measure == "entropy" else disagreement(beliefs)
    return value.astype(np.float32).reshape(states.shape[:-1])


def outcome_disagreement(model: Classifier, states: np.ndarray, lengths: np.ndarray,
                         feasibility: np.ndarray, camera: Camera | None = None) -> np.ndarray:
    """``states: (N, T, D)`` trajectories (``lengths: (N,)``) -> ``(N,)`` in [0, 1]: 4 p (1 - p)
    for the share p of hypotheses whose mode sequence succeeds under ``feasibility``
    (0: all agree; 1: an even split)."""
    n, t, d = states.shape
    beliefs = head_beliefs(model, states.reshape(-1, d), camera).reshape(model.config.heads, n, t, -1)
    votes = np.stack([predicted_success(head.argmax(-1), feasibility, lengths) for head in beliefs])
    share = votes.mean(0)
    return (4.0 * share * (1.0 - share)).astype(np.float32)
