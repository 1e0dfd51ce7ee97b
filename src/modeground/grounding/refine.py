"""Boundary-targeted counterfactuals (beyond the paper): after training, further rounds of
probes of the classifier's own mode boundaries, labelled by the oracle, each followed by
fine-tuning on all replays.  Uniform detours seldom test the places where a grounding is
wrong; a probe jumps to a boundary point from a mode whose round trip the spec allows
for one side of it and not the other, so its label says which side the point is on
(``modeground.perturb.perturb_probe``; docs/nav-measurements.md, "Measured")."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from modeground.data import TrajectorySet
from modeground.grounding.model import ModeClassifier
from modeground.grounding.train import TrainConfig, Trainer


@dataclass(frozen=True)
class RefineConfig:
    """The defaults of ``run nav`` (docs/nav-measurements.md, "Measured"): each round adds as
    many replays as the first training had and fine-tunes on all of them."""

    rounds: int = 2  # boundary-targeted rounds after the first training
    epochs: int = 20
    lr: float = 3e-3
    batch_size: int = 200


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


def fine_tune(model: ModeClassifier, data: TrajectorySet, feasibility: np.ndarray, base: TrainConfig,
              config: RefineConfig, progress: Callable[[int, dict], None] | None = None,
              workdir: Path | None = None, resume: bool = False) -> tuple[ModeClassifier, dict[str, float]]:
    """Continues training the one-hypothesis ``model`` on ``data`` with the losses of
    ``base``, at the full success weight, for ``config.epochs`` with a short warm-up;
    returns the tuned model and its loss terms on ``data``. With ``workdir`` it checkpoints
    there four times, and ``resume`` continues from the last checkpoint."""
    tuned = replace(base, hidden=model.config.hidden, hypotheses=1, race_epochs=0, epochs=config.epochs,
                    lr=config.lr, batch_size=config.batch_size, warmup_epochs=2, success_weight_start=None,
                    checkpoint_every=max(1, config.epochs // 4))
    trainer = Trainer(data, feasibility, tuned, workdir)
    trainer.model.load_state_dict(model.state_dict())
    tuned_model = trainer.run(resume=resume, progress=progress)
    # the losses before .cpu(), which moves the trainer's own model off its data's device
    losses = {k: float(v[0]) for k, v in trainer.full_losses().items()}
    return tuned_model.cpu(), losses
