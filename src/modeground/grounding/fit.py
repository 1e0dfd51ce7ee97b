"""A grounding trained and saved, whatever the method (GLiDE, an ablation, k-means), and
read back: what the ``train`` and ``evaluate`` commands and the run loop call."""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Callable, Protocol

import numpy as np

from modeground.baselines.kmeans import KMeansSegmenter
from modeground.data import TrajectorySet
from modeground.errors import InputError
from modeground.frames import Camera
from modeground.grounding.ablations import ablate
from modeground.grounding.model import ModeClassifier
from modeground.grounding.train import TrainConfig, control_features, train_classifier
from modeground.grounding.uncertainty import Classifier, Measure, head_beliefs, outcome_disagreement, uncertainty
from modeground.grounding.vision import ImageModeClassifier
from modeground.io import write_json_atomic
from modeground.spec import TaskSpec


class Segmenter(Protocol):
    def predict(self, states: np.ndarray) -> np.ndarray: ...


@dataclass
class Grounding:
    """A trained segmenter with the spec it was trained under and the columns it reads:
    ``columns`` are the names of the state columns it takes, in order, out of states laid
    out as ``feature_names`` (the domain's full layout). An image classifier reads what
    ``camera`` observes of whole states (``columns`` is the full layout: a camera renders
    the scene, which the features the spec selects need not pin down)."""

    model: Segmenter
    spec: TaskSpec
    columns: tuple[str, ...]
    feature_names: tuple[str, ...]
    camera: Camera | None = None

    def predict(self, states: np.ndarray) -> np.ndarray:
        """``states: (..., D)`` in the full layout -> ``(...) int64`` modes."""
        states = self._own_columns(states)
        if self.camera is None:
            return self.model.predict(states)
        flat = np.asarray(states).reshape(-1, states.shape[-1])
        return head_beliefs(self.model, flat, self.camera)[0].argmax(-1).reshape(states.shape[:-1])

    def uncertainty(self, states: np.ndarray, measure: Measure = "entropy") -> np.ndarray:
        """``states: (..., D)`` in the full layout -> ``(...) float32``, how unsure the
        classifier is of each state's mode (:mod:`~modeground.grounding.uncertainty`)."""
        return uncertainty(self._classifier(), self._own_columns(states), measure, self.camera)

    def outcome_disagreement(self, trajectories: TrajectorySet) -> np.ndarray:
        """``(N,)`` how evenly the classifier's hypotheses split on whether each of
        ``trajectories`` (the full layout) succeeds (:func:`~modeground.grounding.uncertainty.outcome_disagreement`)."""
        return outcome_disagreement(self._classifier(), self._own_columns(trajectories.states), trajectories.lengths,
                                    self.spec.feasibility_matrix(), self.camera)

    def _classifier(self) -> Classifier:
        """The model, where it has mode beliefs (a classifier, not k-means)."""
        if not isinstance(self.model, Classifier):
            raise InputError(f"a {type(self.model).__name__} has no mode beliefs to be unsure of")
        return self.model

    def _own_columns(self, states: np.ndarray) -> np.ndarray:
        if self.columns == self.feature_names:
            return states
        index = [self.feature_names.index(name) for name in self.columns]
        return np.asarray(states)[..., index]


def fit_grounding(spec: TaskSpec, data: TrajectorySet, config: TrainConfig, out: str | Path,
                  ablation: str | None = None, resume: bool = False,
                  progress: Callable[[int, dict], None] | None = None,
                  camera: Camera | None = None) -> tuple[Grounding, dict]:
    """Trains the classifier (or the k-means baseline) under ``ablation`` on ``data`` and
    saves it in ``out``; ``resume`` continues an interrupted training there. ``camera``:
    the classifier reads what it observes of the whole states, and the dynamics loss models
    the changes of the spec's features, as it does for a state classifier (k-means and the
    ``states`` ablation read the selected features)."""
    out = Path(out)
    camera = _camera_read(ablation, camera)
    full_names = data.feature_names
    spec, data, config = ablate(ablation, spec, data, config)
    config = training_with_camera(config, spec, camera)
    controls = control_features(data, config)
    if camera is None:
        data = data.select_features(spec.features)
    if ablation == "kmeans":
        started = time.perf_counter()
        model = KMeansSegmenter(spec.num_modes, config.seed).fit(data.subset(data.success))
        out.mkdir(parents=True, exist_ok=True)
        model.save(out)
        summary = {"train_seconds": time.perf_counter() - started, "num_modes": spec.num_modes}
    else:
        model, summary = train_classifier(data, spec.feasibility_matrix(), config, workdir=out, resume=resume,
                                          progress=progress, camera=camera, controls=controls)
        model.save(out)
        summary["num_modes"] = spec.num_modes
        write_json_atomic(out / "train.json", {"config": asdict(config), "spec": spec.to_dict(),
                                                "ablation": ablation, "summary": summary})
    return Grounding(model, spec, data.feature_names, full_names, camera), summary


def _camera_read(ablation: str | None, camera: Camera | None) -> Camera | None:
    """What ``ablation`` observes: k-means and the ``states`` ablation read states alone."""
    return None if ablation in ("kmeans", "states") else camera


def training_epochs(config: TrainConfig, spec: TaskSpec, camera: Camera | None, ablation: str | None = None) -> int:
    """The epochs :func:`fit_grounding` reports progress over, its restarts together."""
    return training_with_camera(config, spec, _camera_read(ablation, camera)).total_epochs


def training_with_camera(config: TrainConfig, spec: TaskSpec, camera: Camera | None) -> TrainConfig:
    """``config`` as an image classifier under ``spec`` trains: it is given whole states,
    and its dynamics loss models the spec's features of them, as a state classifier's
    does (modelling every feature instead gave a mode accuracy of 0.443 against 0.472 on
    Lift seed 0, development; docs/pixels.md); it races at ``config.image_race_epochs``
    where that is set. Why: a CNN's hypotheses separate later than a state classifier's.
    At the 2D schedule's race, most of the 8 still called every replay alike (balanced
    label accuracy 0.5), and the race kept one that never learned on 1 of 4 training seeds
    (5 modes, development seed 10). Record seeds 0 and 3 did not confirm a gain (one
    better, one worse; docs/pixels.md). A frozen keypoint encoder's heads race as a state
    classifier's do: their inputs are positions from the first update on. It trains
    ``config.image_restarts`` restarts where that is set (consumed: the result's
    ``restarts``, so that its restart 0 is the same training as a one-restart run's)."""
    if camera is None:
        return config
    later = config.image_race_epochs if config.image_encoder == "end-to-end" else None
    return replace(config, dynamics_features=tuple(spec.features), race_epochs=later or config.race_epochs,
                   restarts=config.image_restarts or config.restarts, image_restarts=None)


def load_segmenter(directory: str | Path) -> tuple[Segmenter, TaskSpec | None]:
    """A saved classifier or k-means model and, where saved, the spec it was trained with."""
    directory = Path(directory)
    meta_path = directory / "model.json"
    if not meta_path.is_file():
        raise InputError("no model.json here; expected a model directory written by 'modeground train'", str(directory))
    meta = json.loads(meta_path.read_text())
    kinds = {"kmeans": lambda: KMeansSegmenter.load(directory, meta), "cnn": lambda: ImageModeClassifier.load(directory)}
    model = kinds.get(meta.get("kind"), lambda: ModeClassifier.load(directory))()
    spec = None
    if (directory / "train.json").is_file():
        spec = TaskSpec.from_dict(json.loads((directory / "train.json").read_text())["spec"])
    return model, spec


def load_grounding(directory: str | Path, feature_names: tuple[str, ...], spec: TaskSpec | None = None) -> Grounding:
    """A saved model as the :class:`Grounding` of states laid out as ``feature_names``, under
    ``spec`` (default: the one saved with it), reading the columns of the spec's features."""
    model, saved = load_segmenter(directory)
    spec = spec or saved
    if spec is None:
        raise InputError("no train.json here to say which spec the model was trained with; give the spec",
                         str(directory))
    layout = TrajectorySet(np.zeros((1, 1, len(feature_names)), np.float32), np.ones(1, bool),
                           feature_names=tuple(feature_names))
    return Grounding(model, spec, layout.select_features(spec.features).feature_names, tuple(feature_names))


def input_width(model: Segmenter) -> int:
    """How many state columns ``model`` reads."""
    if isinstance(model, KMeansSegmenter):
        return int(model.centres.shape[1])
    return int(model.config.input_dim)

