"""Fine-tuning after further rounds of labelled replays (beyond the paper): a domain's
probes of the classifier's own mode boundaries, each round followed by fine-tuning on
all replays.  Uniform detours seldom test the places where a grounding is
wrong; a probe jumps to a boundary point from a mode whose round trip the spec allows
for one side of it and not the other, so its label says which side the point is on
(the 2D task's ``perturb_probe``; history/nav-measurements.md, "Measured")."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from modeground.data import TrajectorySet
from modeground.frames import Camera
from modeground.grounding.model import ModeClassifier
from modeground.grounding.train import TrainConfig, Trainer
from modeground.grounding.vision import ImageModeClassifier


@dataclass(frozen=True)
class RefineConfig:
    """The defaults of ``run nav`` (history/nav-measurements.md, "Measured"): each round adds as
    many replays as the first training had and fine-tunes on all of them."""

    rounds: int = 2  # boundary-targeted rounds after the first training
    epochs: int = 20
    lr: float = 3e-3
    batch_size: int = 200


def fine_tune(model: ModeClassifier | ImageModeClassifier, data: TrajectorySet, feasibility: np.ndarray,
              base: TrainConfig, config: RefineConfig, progress: Callable[[int, dict], None] | None = None,
              workdir: Path | None = None, resume: bool = False,
              camera: Camera | None = None,
              controls: TrajectorySet | None = None) -> tuple[ModeClassifier | ImageModeClassifier, dict[str, float]]:
    """Continues training the one-hypothesis ``model`` on ``data`` with the losses of
    ``base``, at the full success weight, for ``config.epochs`` with a short warm-up;
    returns the tuned model and its loss terms on ``data``. With ``workdir`` it checkpoints
    there four times, and ``resume`` continues from the last checkpoint. ``camera``: an
    image classifier's, and ``controls``, as for :class:`~modeground.grounding.train.Trainer`."""
    tuned = replace(base, hidden=model.config.hidden, hypotheses=1, race_epochs=0, epochs=config.epochs,
                    lr=config.lr, batch_size=config.batch_size, warmup_epochs=2, success_weight_start=None,
                    checkpoint_every=max(1, config.epochs // 4))
    trainer = Trainer(data, feasibility, tuned, workdir, camera=camera, controls=controls)
    trainer.model.load_state_dict(model.state_dict())
    tuned_model = trainer.run(resume=resume, progress=progress)
    # the losses before .cpu(), which moves the trainer's own model off its data's device
    losses = {k: float(v[0]) for k, v in trainer.full_losses().items()}
    return tuned_model.cpu(), losses
