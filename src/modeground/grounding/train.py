"""Training the grounding classifier from success-labelled trajectories.

What the paper leaves open, chosen by measurement (history/nav-measurements.md, "Training, as measured"):
- *Success weight ramp.*  L_succ averages over the T-1 steps, so with a small lambda_s a
  grounding that drops an intermediate mode (successes then jump over it once, costing
  lambda_s / (T-1)) beats the truth; with a large one from the start, the early, nearly
  linear network freezes into parallel bands that leave failures unexplained.  lambda_s
  therefore rises geometrically from ``success_weight_start`` to ``weights.success``
  over ``anneal_epochs``.
- *Race.*  ``hypotheses`` independent MLPs train together for ``race_epochs``; the one
  whose hard mode sequences best predict the training success labels (balanced
  accuracy) is kept (lowest loss on ties; or, with ``race_by="loss"``, the one with the
  lowest training loss) —
  training signals only, never the ground truth — and trains alone
  (its Adam moments carried over) with a cosine learning-rate decay to ``epochs``.
- *Initial-mode prior* (``weights.initial_mode_prior``): see ``losses.initial_mode_prior``;
  evaluated on points drawn uniformly from the box the training states span.
- *Committee* (``committee``): no race; every hypothesis trains to the end and the model
  keeps them all, so that their disagreement can say where the labels leave the
  grounding open (``grounding.uncertainty``); head 0 predicts.
- *Restarts* (``restarts``, default 1): independent races trained to the end, the one
  with the lowest final training loss kept; see ``train_classifier``.
- Mini-batches of trajectories: on a CPU the same wall time buys ~10x the updates of
  full-batch training.
- *L_fail in log space* (``log_failures``, ``run nav``'s default, not ``TrainConfig``'s):
  see ``losses.log_failure_loss``.

State is checkpointed every ``checkpoint_every`` epochs; ``resume=True`` continues from it
and ends with the same weights as an uninterrupted run.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable, Iterator, Literal, NamedTuple

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from modeground.data import TrajectorySet
from modeground.errors import InputError
from modeground.frames import Camera, FrameReader, frames_digest, write_frames
from modeground.grounding.keypoints import KeypointPretraining, pretrain_keypoints
from modeground.grounding.losses import (
    LossWeights,
    dynamics_steps,
    initial_mode_prior,
    outcome_loss,
    outcome_rates,
    total_loss,
)
from modeground.grounding.model import ClassifierConfig, DynamicsModel, ModeClassifier
from modeground.grounding.vision import IMAGE_CHUNK, ImageClassifierConfig, ImageModeClassifier
from modeground.io import atomic_path, json_form, with_defaults, write_json_atomic
from modeground.metrics import balanced_accuracy, predicted_success
from modeground.nn import pick_device

EVAL_CHUNK = 1000  # trajectories per forward pass when the whole training set is evaluated
NORMALIZATION_IMAGES = 4096  # distinct training images the mean image and spread are fitted on
IMAGE_PRIOR_POINTS = 250  # images per update for the initial-mode prior: 1000, as for states, doubled the time
PRIOR_IMAGES = 10_000  # a camera that renders any state: images of the box's points, drawn once, the prior's pool
IMAGE_EVAL_CHUNK = 100  # the same of images: ~3000 distinct images, ~0.5 GB of a CNN's activations


@dataclass(frozen=True)
class TrainConfig:
    hidden: tuple[int, ...] = (64, 64)
    hypotheses: int = 8
    race_epochs: int = 40
    epochs: int = 300
    batch_size: int = 100
    lr: float = 1e-2
    warmup_epochs: int = 10
    final_lr_fraction: float = 0.01
    weights: LossWeights = field(default_factory=lambda: LossWeights(
        success=300.0, failure=1.0, init_final=1.0, initial_mode_prior=0.1))
    success_weight_start: float | None = 10.0
    anneal_epochs: int = 40
    prior_points: int = 1000
    prior_on_states: bool = False  # the prior's points: training states instead of the box they span
    failures_keep_final: bool = True  # see losses.total_loss
    log_failures: bool = False  # L_fail in log space, see losses.log_failure_loss
    dynamics_sees_state: bool = True  # psi of the state too (False: the paper's); see DynamicsModel
    race_by: Literal["labels", "loss"] = "labels"  # what keeps a hypothesis; see Trainer._keep_best
    image_race_epochs: int | None = None  # an image classifier's race (None: race_epochs); see training_with_camera
    # how an image classifier's encoder learns: "end-to-end" by the GLiDE losses, the paper's; "keypoints"
    # pretrained as a keypoint autoencoder for keypoint_updates steps, then frozen (grounding.keypoints)
    image_encoder: Literal["end-to-end", "keypoints"] = "end-to-end"
    keypoint_updates: int = KeypointPretraining.updates
    # a frozen encoder's keypoints (its last convolution's width); see Trainer._image_classifier
    frozen_keypoints: int = ImageClassifierConfig.channels[-1]
    keypoint_components: int = 0  # a frozen encoder's heads read this many principal components (0: every keypoint)
    # an image classifier reads each pixel's change from the still scene (ImageModeClassifier.change_images)
    image_background: bool = False
    restarts: int = 1  # independent races trained to the end; see train_classifier
    image_restarts: int | None = None  # an image classifier's restarts (None: restarts); see training_with_camera
    committee: bool = False  # every hypothesis trained to the end and kept (no race): see grounding.uncertainty
    checkpoint_every: int = 25
    seed: int = 0
    dynamics_features: tuple[str, ...] = ()  # the features L_dyn models (TrajectorySet.select_features); () all
    # features the robot actuates (say the hand's position and the gripper's opening), read from the
    # full state: psi sees their change over the step it predicts instead of the last change of the
    # state (see DynamicsModel); () the paper's input
    dynamics_controls: tuple[str, ...] = ()
    min_updates: int = 0  # the schedule's least optimizer steps; see for_trajectories

    def __post_init__(self) -> None:
        if self.race_by not in ("labels", "loss"):
            raise ValueError(f"race_by must be 'labels' or 'loss', not {self.race_by!r}")
        if self.frozen_keypoints < 1:
            raise ValueError(f"frozen_keypoints must be at least 1, not {self.frozen_keypoints}")
        if self.restarts < 1:
            raise ValueError(f"restarts must be at least 1, not {self.restarts}")
        if self.keypoint_components < 0:
            raise ValueError(f"keypoint_components must be at least 0, not {self.keypoint_components}")
        if self.image_restarts is not None and self.image_restarts < 1:
            raise ValueError(f"image_restarts must be at least 1, not {self.image_restarts}")
        if self.image_encoder not in IMAGE_ENCODERS:
            raise InputError(f"option '--image-encoder' is {self.image_encoder!r}; expected one of "
                             f"{', '.join(IMAGE_ENCODERS)}")

    @property
    def total_epochs(self) -> int:
        """The epochs of every restart together, as ``train_classifier`` reports progress."""
        return self.epochs * self.restarts

    def for_trajectories(self, count: int) -> TrainConfig:
        """The schedule for a training set of ``count`` trajectories. Where its epochs would
        take fewer than ``min_updates`` optimizer steps, every epoch count (warm-up, race,
        success-weight ramp, checkpoints and the end) is stretched by one factor, so that the
        schedule keeps its updates: a budget of 1000 oracle calls trains on a quarter of
        ``run nav``'s 4000 replays, and at its 60 epochs the race and the decay had a
        quarter of the steps they were chosen with (docs/label-efficiency.md)."""
        batches = math.ceil(count / self.batch_size)
        if batches == 0 or self.epochs * batches >= self.min_updates:
            return self

        def stretch(epochs: int) -> int:  # epochs * min_updates / (self.epochs * batches), rounded up, exactly
            return -(-epochs * self.min_updates // (self.epochs * batches))

        return replace(self, epochs=stretch(self.epochs), race_epochs=stretch(self.race_epochs),
                       warmup_epochs=stretch(self.warmup_epochs), anneal_epochs=stretch(self.anneal_epochs),
                       checkpoint_every=stretch(self.checkpoint_every))


IMAGE_ENCODERS = ("end-to-end", "keypoints")

# each form of L_fail at its measured weight (history/nav-measurements.md)
FAILURE_LOSSES = {"paper": 1.0, "log": 0.5}


def with_failure_loss(config: TrainConfig, form: str) -> TrainConfig:
    """``config`` with L_fail in ``form`` ("paper" or "log", see ``losses.log_failure_loss``) at its weight."""
    if form not in FAILURE_LOSSES:
        raise ValueError(f"unknown failure loss {form!r}; expected one of {', '.join(FAILURE_LOSSES)}")
    return replace(config, log_failures=form == "log", weights=replace(config.weights, failure=FAILURE_LOSSES[form]))


@dataclass
class _Batchable:
    """The trajectory set as tensors on the training device.

    Replays repeat their demonstration outside the perturbed span (and padding repeats
    last rows), so a batch holds few distinct states (2D nav: ~30%); the classifier runs
    on the distinct ones and its outputs are gathered back, which cuts the forward and
    backward passes by that factor. The losses are the same up to float rounding (matmuls
    over fewer rows sum in another order), which is enough to move a trained result."""

    distinct: torch.Tensor | _FrameTable  # (U, D) float32 distinct states, or what a camera observes of them
    where: torch.Tensor    # (N, T) int64, each step's row in ``distinct``
    mask: torch.Tensor     # (N, T) bool
    success: torch.Tensor  # (N,) bool
    lengths: torch.Tensor  # (N,) int64
    deltas: torch.Tensor | None = None  # (N, T-1, D) s_{t+1} - s_t (data.state_changes) over its spread, for L_dyn
    positions: torch.Tensor | None = None  # (N, T, D) s_t standardised, psi's state input
    controls: torch.Tensor | None = None  # (N, T-1, C) u_{t+1} - u_t of the actuated features over its spread
    onsets: _Onsets | None = None  # the perturbed replays' onset states, for the outcome loss

    @classmethod
    def of(cls, data: TrajectorySet, device: torch.device, with_deltas: bool = False, camera: Camera | None = None,
           frames: Path | None = None, dynamics_features: tuple[str, ...] = (),
           controls: TrajectorySet | None = None) -> _Batchable:
        """With a ``camera``, the classifier's inputs are its images of the distinct states
        and their proprioception, the images kept in the frame file ``frames`` (in memory
        where None; see :class:`_FrameTable`). ``controls``: the same trajectories' actuated
        features (:func:`control_features`), whose changes psi reads (with ``with_deltas``)."""
        deltas = positions = changes = None
        if with_deltas:
            modelled = data.select_features(dynamics_features) if dynamics_features else data
            deltas = _over_spread(modelled.state_changes(), data.mask, device)
            valid = modelled.states[data.mask]
            standard = (modelled.states - valid.mean(0)) / valid.std(0).clip(1e-6)
            positions = torch.from_numpy(standard.astype(np.float32)).to(device)
            if controls is not None:
                changes = _over_spread(controls.state_changes(), data.mask, device)
        distinct, where = distinct_rows(data.states.reshape(-1, data.states.shape[2]))
        where = where.reshape(data.states.shape[:2])
        table = torch.from_numpy(distinct).to(device) if camera is None else \
            _FrameTable.of(camera, distinct, frames, data.digest(), device)
        return cls(table, torch.from_numpy(where).to(device), torch.from_numpy(data.mask).to(device),
                   torch.from_numpy(data.success).to(device), torch.from_numpy(data.lengths).to(device), deltas,
                   positions, changes, _Onsets.of(data, where, table, device))

    def __len__(self) -> int:
        return len(self.where)

    def encode(self, model: ImageModeClassifier) -> None:
        """Replaces the images, the distinct ones' and the onsets' (rows of them), by ``model``'s keypoints of them."""
        self.distinct = _EncodedTable.of(model, self.distinct)
        if self.onsets is not None:
            self.onsets = replace(self.onsets, inputs=self.distinct[self.onsets.rows])

    def log_beliefs(self, model: ModeClassifier, index=slice(None)) -> torch.Tensor:
        """``(H, B, T, K)`` log-softmax beliefs for the trajectories ``index``, each
        distinct state evaluated (and normalised) once, then gathered back to its steps."""
        rows, back = self._distinct_in(self.where[index])
        out = torch.log_softmax(classify(model, self.distinct[rows]), dim=-1)
        # gather, not out[:, back]: the latter's backward accumulates in a thread-dependent
        # order on a CPU (runs of one seed drift apart); gather's scatter-add does not, and
        # costs a third of index_select's backward
        flat = back.reshape(1, -1, 1).expand(out.shape[0], -1, out.shape[-1])
        return out.gather(1, flat).reshape(out.shape[0], *back.shape, out.shape[-1])

    def _distinct_in(self, where: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``where: (B, T)`` rows of ``distinct`` -> ``(rows, back)`` as ``torch.unique(where,
        return_inverse=True)`` gives them (rows ascending), by marking instead of sorting:
        half the time on a batch's 10^4 indices."""
        seen = torch.zeros(len(self.distinct), dtype=torch.bool, device=where.device)
        seen[where.reshape(-1)] = True
        rows = seen.nonzero().squeeze(1)
        position = torch.empty(len(self.distinct), dtype=torch.int64, device=where.device)
        position[rows] = torch.arange(len(rows), device=where.device)
        return rows, position[where]

    def losses(self, model: ModeClassifier, feasibility, weights, index=slice(None),
               dynamics: DynamicsModel | None = None, failures_keep_final: bool = True,
               log_failures: bool = False) -> dict[str, torch.Tensor]:
        pair = None
        if dynamics is not None:
            n, t = dynamics_steps(self.mask[index])
            rows = torch.arange(len(self), device=self.mask.device)[index][n]
            # psi at step t sees s_t - s_{t-1} (or the controls' u_{t+1} - u_t) and s_t, and predicts s_{t+1} - s_t
            seen = self.deltas[rows, t - 1] if self.controls is None else self.controls[rows, t]
            pair = ((n, t), self.deltas[rows, t], dynamics(seen, self.positions[rows, t]))
        return total_loss(self.log_beliefs(model, index), feasibility, self.mask[index], self.success[index],
                          self.lengths[index], weights, pair, failures_keep_final, log_failures)


class Encoded(NamedTuple):
    """What a frozen image encoder made of some images: ``keypoints (B, 2 * keypoints)``, and
    their ``proprio (B, P)``."""

    keypoints: torch.Tensor
    proprio: torch.Tensor


def classify(model: ModeClassifier | ImageModeClassifier, inputs: torch.Tensor | tuple) -> torch.Tensor:
    """``model``'s logits of ``inputs``: states, a :class:`_FrameTable`'s (images,
    proprioception), or their :class:`Encoded` keypoints."""
    if isinstance(inputs, Encoded):
        return model.heads(*inputs)
    return model(*inputs) if isinstance(inputs, tuple) else model(inputs)


class _EncodedTable:
    """A :class:`_FrameTable`'s images as a frozen encoder sees them, indexed the same way:
    ``table[rows: (B,) int64] -> Encoded``."""

    def __init__(self, keypoints: torch.Tensor, proprio: torch.Tensor):
        self.keypoints, self.proprio = keypoints, proprio

    @classmethod
    @torch.no_grad()
    def of(cls, model: ImageModeClassifier, table: _FrameTable) -> _EncodedTable:
        return cls(torch.cat([model.features(images) for images in table.image_chunks()]), table.proprio)

    def __len__(self) -> int:
        return len(self.keypoints)

    def __getitem__(self, rows: torch.Tensor) -> Encoded:
        return Encoded(self.keypoints[rows], self.proprio[rows])


class _FrameTable:
    """What a camera observes of the distinct states, as a table the trainer indexes like
    a tensor: ``table[rows: (B,) int64] -> (images (B, H, W, C) uint8, proprio (B, P)
    float32)`` on the training device, the images read from a frame file
    (:mod:`modeground.frames`) or held in memory."""

    def __init__(self, read: Callable[[np.ndarray], np.ndarray], proprio: np.ndarray, device: torch.device):
        self.read, self.count, self.device = read, len(proprio), device
        self.proprio = torch.from_numpy(np.asarray(proprio, np.float32)).to(device)

    @classmethod
    def of(cls, camera: Camera, states: np.ndarray, path: Path | None, digest: str, device: torch.device) -> _FrameTable:
        """``camera``'s images of ``states: (U, D)``, written to ``path`` unless it already
        holds those of ``digest`` (the training data's)."""
        proprio = camera.proprio(states)
        if path is None:
            images = camera.render(states)
            return cls(lambda rows: images[rows], proprio, device)
        if frames_digest(path) != digest:
            write_frames(path, len(states), camera.shape, lambda a, b: camera.render(states[a:b]), digest)
        return cls(FrameReader(path).read, proprio, device)

    def __len__(self) -> int:
        return self.count

    def __getitem__(self, rows: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return torch.from_numpy(self.read(rows.cpu().numpy())).to(self.device), self.proprio[rows.to(self.device)]

    def image_chunks(self, size: int = IMAGE_CHUNK) -> Iterator[torch.Tensor]:
        """Every image in order, ``(B, H, W, C) uint8`` at most ``size`` at a time."""
        for start in range(0, self.count, size):
            yield self[torch.arange(start, min(start + size, self.count), device=self.device)][0]


def _over_spread(changes: np.ndarray, mask: np.ndarray, device: torch.device) -> torch.Tensor:
    """``changes: (N, T-1, D)`` divided by their spread over the valid pairs of ``mask: (N, T)``."""
    scale = changes[mask[:, 1:]].std(0).clip(1e-6)
    return torch.from_numpy((changes / scale).astype(np.float32)).to(device)


def control_features(data: TrajectorySet, config: TrainConfig) -> TrajectorySet | None:
    """``data``'s ``config.dynamics_controls`` features where the dynamics loss reads them
    (``data`` in full, before the spec's features are selected), else None."""
    if not config.dynamics_controls or config.weights.dynamics <= 0:
        return None
    return data.select_features(config.dynamics_controls)


@dataclass
class _Onsets:
    """The input where each recorded perturbation began, with its replay's label and kind."""

    inputs: torch.Tensor | tuple  # (M, D) float32 states, or (M, H, W, C) uint8 images and (M, P) proprioception
    rows: torch.Tensor  # (M,) int64 the inputs' rows of the distinct inputs (``inputs == table[rows]``)
    success: torch.Tensor  # (M,) float32
    kinds: torch.Tensor    # (M, G) one-hot
    names: tuple[str, ...]  # (G,) the kinds

    @classmethod
    def of(cls, data: TrajectorySet, where: np.ndarray, table, device: torch.device) -> _Onsets | None:
        """``where: (N, T)`` each step's row of ``table``, the distinct inputs."""
        rows = np.flatnonzero(data.perturbed)
        if not len(rows):
            return None
        names = tuple(sorted({data.perturbations[i] for i in rows}))
        kinds = np.eye(len(names), dtype=np.float32)[[names.index(data.perturbations[i]) for i in rows]]
        onset_rows = torch.from_numpy(where[rows, data.perturbed_steps[rows, 0]]).to(device)
        return cls(table[onset_rows], onset_rows, torch.from_numpy(data.success[rows].astype(np.float32)).to(device),
                   torch.from_numpy(kinds).to(device), names)

    def beliefs(self, model: ModeClassifier) -> torch.Tensor:
        return torch.softmax(classify(model, self.inputs), dim=-1)

    def loss(self, model: ModeClassifier) -> torch.Tensor:
        return outcome_loss(self.beliefs(model), self.success, self.kinds)

    def rates(self, model: ModeClassifier) -> dict[str, list[float]]:
        """Each kind's success rate per mode, the first hypothesis's."""
        rates = outcome_rates(self.beliefs(model), self.success, self.kinds)[0]
        return {name: [round(float(r), 4) for r in row] for name, row in zip(self.names, rates)}


def distinct_rows(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``rows: (M, D) float32`` -> ``(distinct (U, D), where (M,))`` with ``distinct[where] == rows``,
    ``distinct`` in lexicographic order as ``np.unique(rows, axis=0)`` gives it (which,
    unlike this, would merge -0.0 with 0.0).

    Compares each row's bytes as one value, then sorts only the distinct rows:
    ``np.unique(axis=0)`` sorts all of them column by column (~1 s on the 10^6 rows of a
    refined training set). The order is kept because it fixes the order in which
    gradients are summed, and with it trained results to the last bit."""
    rows = np.ascontiguousarray(rows)
    keys = rows.view(np.dtype((np.void, rows.dtype.itemsize * rows.shape[1]))).ravel()
    _, first, where = np.unique(keys, return_index=True, return_inverse=True)
    distinct = rows[first]
    order = np.lexsort(distinct.T[::-1])
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return distinct[order], rank[where.ravel()]


def loss_weights(config: TrainConfig, epoch: float) -> LossWeights:
    """The success weight rises (or falls) geometrically from ``success_weight_start`` to
    ``weights.success`` over ``anneal_epochs``; the other weights stay as configured."""
    if config.success_weight_start is None:
        return config.weights
    progress = min(epoch / max(1, config.anneal_epochs), 1.0)
    start, end = config.success_weight_start, config.weights.success
    return replace(config.weights, success=start * (end / start) ** progress)


def learning_rate(config: TrainConfig, epoch: float) -> float:
    """Linear warm-up, constant through the race, then cosine decay to the final fraction."""
    if epoch < config.warmup_epochs:
        return config.lr * (epoch + 1) / config.warmup_epochs
    if epoch < config.race_epochs:
        return config.lr
    progress = (epoch - config.race_epochs) / max(1, config.epochs - config.race_epochs)
    low = config.lr * config.final_lr_fraction
    return low + 0.5 * (config.lr - low) * (1 + math.cos(math.pi * min(progress, 1.0)))


class Trainer:
    """Trains a :class:`ModeClassifier`; ``run()`` returns the kept one-hypothesis model."""

    def __init__(self, data: TrajectorySet, feasibility: np.ndarray, config: TrainConfig,
                 workdir: str | Path | None = None, device: torch.device | None = None, camera: Camera | None = None,
                 frames: Path | None = None, controls: TrajectorySet | None = None,
                 encoder: dict[str, torch.Tensor] | None = None):
        """With a ``camera`` the classifier is a CNN on its images of the states
        (:mod:`~modeground.grounding.vision`), kept in ``frames`` (default
        ``workdir/frames.h5``); the
        dynamics loss, where weighted, still models the states (``config.dynamics_features``
        of them). ``controls``: the same trajectories' ``config.dynamics_controls`` features
        (:func:`control_features`), whose changes psi reads. ``encoder``: a keypoint
        encoder pretrained on these images (its state dict), frozen as it is instead of
        pretraining one."""
        self.started = time.perf_counter()
        self.seconds_before = 0.0  # spent in earlier sessions, up to the checkpoint resumed from
        self.config = config
        self.device = device or pick_device()
        self.workdir = Path(workdir) if workdir else None
        if frames is None and self.workdir:
            frames = self.workdir / "frames.h5"
        if frames is not None and camera is not None:
            frames.parent.mkdir(parents=True, exist_ok=True)
        self.data = _Batchable.of(data, self.device, config.weights.dynamics > 0, camera, frames,
                                  config.dynamics_features, controls)
        self.data_sha256 = data.digest()
        self.feasibility = torch.as_tensor(feasibility, dtype=torch.float32, device=self.device)
        self.images = camera is not None
        self.frozen_encoder = self.images and config.image_encoder == "keypoints"
        self.pretrained_encoder = encoder
        self.eval_chunk = IMAGE_EVAL_CHUNK if self.images and not self.frozen_encoder else EVAL_CHUNK
        if self.images:
            self.model = self._image_classifier(camera, feasibility.shape[0])
        else:
            self.model = ModeClassifier(ClassifierConfig(
                input_dim=data.states.shape[2], num_modes=feasibility.shape[0], hidden=config.hidden,
                heads=config.hypotheses, feature_names=tuple(data.feature_names)), seed=config.seed).to(self.device)
        modelled = self.data.deltas.shape[-1] if self.data.deltas is not None else 0
        seen = self.data.controls.shape[-1] if self.data.controls is not None else None
        self.dynamics = (DynamicsModel(config.hypotheses, feasibility.shape[0], modelled,
                                       config.dynamics_sees_state, seen).to(self.device)
                         if config.weights.dynamics > 0 else None)
        valid = data.states[data.mask]
        self.model.set_normalization(*self._normalization_sample(valid),
                                     **({"chunks": self.data.distinct.image_chunks()} if self.images else {}))
        self.low, self.high = torch.from_numpy(valid.min(0)), torch.from_numpy(valid.max(0))  # the prior's box
        any_state = self.images and getattr(camera, "renders_any_state", False)  # a user's camera may not say
        self.prior_images = self._box_images(camera) if any_state else None
        self.valid_states = torch.from_numpy(valid).to(self.device) if config.prior_on_states else None
        self.optimizer = self._adam()
        self.generator = torch.Generator().manual_seed(config.seed)
        self.epoch = 0
        self.kept_head: int | None = None
        self.history: list[dict] = []

    @property
    def seconds(self) -> float:
        """Seconds spent on the work so far, set-up included, across resumed sessions."""
        return self.seconds_before + time.perf_counter() - self.started

    def _image_classifier(self, camera: Camera, modes: int) -> ImageModeClassifier:
        """The CNN, its last convolution ``frozen_keypoints`` wide where the encoder is frozen.
        Why it is a setting: a frozen encoder's keypoints all follow the one end effector, and
        the heads' training breaks down on copies of one position (on 5-mode development seed
        12's replays the marker's exact position copied 8 times gave an mIoU of 0.055, given
        once 0.939). Fewer keypoints won on development seeds and lost on the record seeds, so
        the default stays 8 (docs/pixels.md, "Two keypoints")."""
        config = self.config
        channels, components = ImageClassifierConfig.channels, 0
        if self.frozen_encoder:
            channels, components = (*channels[:-1], config.frozen_keypoints), config.keypoint_components
        return ImageModeClassifier(ImageClassifierConfig(
            camera.shape, modes, config.hidden, config.hypotheses, channels=channels, views=camera.views,
            proprio=camera.proprio_width, components=components, background=config.image_background),
            seed=config.seed).to(self.device)

    def _parameters(self) -> list[torch.nn.Parameter]:
        """What the GLiDE losses train: the classifier (less a frozen encoder) and psi."""
        frozen = {id(p) for p in self.model.shared_parameters()} if self.frozen_encoder else set()
        return [*(p for p in self.model.parameters() if id(p) not in frozen),
                *(self.dynamics.parameters() if self.dynamics is not None else ())]

    def _adam(self) -> torch.optim.Adam:
        # foreach: PyTorch picks it only for CUDA tensors, though on a CPU it computes the
        # same values with a third of the per-step overhead
        return torch.optim.Adam(self._parameters(), lr=self.config.lr, foreach=True)

    def _losses(self, weights: LossWeights, index) -> dict[str, torch.Tensor]:
        """Every loss term, ``(H,)`` each, on the trajectories ``index`` with this run's L_fail form."""
        return self.data.losses(self.model, self.feasibility, weights, index, self.dynamics,
                                self.config.failures_keep_final, self.config.log_failures)

    # --- the loop --------------------------------------------------------------------

    def run(self, resume: bool = False, progress: Callable[[int, dict], None] | None = None) -> ModeClassifier:
        resumed = bool(resume and self.workdir and (self.workdir / "train_state.json").is_file())
        if resumed:
            self._load_state()
        if self.frozen_encoder:
            self._freeze_encoder(pretrain=not resumed)
        finished_before = self.epoch >= self.config.epochs and (self.kept_head is not None or self.config.committee)
        if finished_before:
            self.started = time.perf_counter()  # reading finished work back is not part of its time
        while self.epoch < self.config.epochs:
            if self.epoch == self.config.race_epochs and self.kept_head is None and not self.config.committee:
                self._keep_best()
            stats = self._train_epoch()
            self.epoch += 1
            if progress:
                progress(self.epoch, stats)
            if self.workdir and self.epoch % self.config.checkpoint_every == 0 and self.epoch < self.config.epochs:
                self._save_state()
        if self.kept_head is None and not self.config.committee:
            self._keep_best()
        # the last checkpoint, whatever checkpoint_every is, so that a rerun finds the work done
        if self.workdir and not finished_before:
            self._save_state()
        return self.model

    def _train_epoch(self) -> dict:
        n = len(self.data)
        order = torch.randperm(n, generator=self.generator).to(self.device)
        steps = math.ceil(n / self.config.batch_size)
        total = 0.0
        for step in range(steps):
            for group in self.optimizer.param_groups:
                group["lr"] = learning_rate(self.config, self.epoch + step / steps)
            index = order[step * self.config.batch_size:(step + 1) * self.config.batch_size]
            weights = loss_weights(self.config, self.epoch + step / steps)
            loss = self._losses(weights, index)["total"].sum()
            if self._uses_outcomes(weights):
                loss = loss + weights.outcome * self.data.onsets.loss(self.model).sum()
            if weights.initial_mode_prior:
                loss = loss + weights.initial_mode_prior * initial_mode_prior(classify(self.model, self._prior_points())).sum()
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.optimizer.step()
            total += loss.item() / steps
        return {"loss": total / self.model.config.heads, "lr": learning_rate(self.config, self.epoch)}

    def _box_images(self, camera: Camera) -> _FrameTable:
        """``PRIOR_IMAGES`` images of points drawn uniformly from the prior's box (a fixed
        draw), where the prior's points are drawn from."""
        generator = torch.Generator().manual_seed(self.config.seed)
        points = self.low + (self.high - self.low) * torch.rand(PRIOR_IMAGES, len(self.low), generator=generator)
        images = camera.render(points.numpy())
        return _FrameTable(lambda rows: images[rows], camera.proprio(points.numpy()), self.device)

    def _freeze_encoder(self, pretrain: bool) -> None:
        """Pretrains the encoder as a keypoint autoencoder on the distinct training images
        (unless resumed: the saved encoder is the pretrained one; or given one), then trains
        on its keypoints of them, standardised (:mod:`~modeground.grounding.keypoints`)."""
        if pretrain and self.pretrained_encoder is not None:
            self.model.encoder.load_state_dict(self.pretrained_encoder)
            self.history.append({"epoch": 0, "keypoint_encoder": "given"})
        elif pretrain:
            losses = pretrain_keypoints(self.model, self.data.distinct,
                                        KeypointPretraining(updates=self.config.keypoint_updates), self.config.seed)
            self.history.append({"epoch": 0, "keypoint_reconstruction": losses})
        self.data.encode(self.model)
        self.model.set_keypoint_normalization(self.data.distinct.keypoints)
        if self.prior_images is not None:
            self.prior_images = _EncodedTable.of(self.model, self.prior_images)

    def _normalization_sample(self, valid: np.ndarray) -> tuple[np.ndarray, ...]:
        """What the classifier's input standardisation is fitted on: the valid states, or
        up to ``NORMALIZATION_IMAGES`` distinct training images and their proprioception
        (a fixed draw)."""
        if not self.images:
            return (valid,)
        count = len(self.data.distinct)
        rows = np.sort(np.random.default_rng(0).choice(count, min(count, NORMALIZATION_IMAGES), replace=False))
        return tuple(x.cpu().numpy() for x in self.data.distinct[torch.from_numpy(rows)])

    def _prior_points(self) -> torch.Tensor:
        """Where the initial-mode prior acts: points drawn uniformly from the box the
        training states span, or training states (``prior_on_states``). An image
        classifier's are images of the box's points where its camera renders any state
        (from ``prior_images``), else training images, up to ``IMAGE_PRIOR_POINTS`` unless
        its encoder is frozen. Why not training images where there is a choice: they are
        the demonstrations' paths and the replays', through every mode, and a prior that
        pulls them to the first mode fights the labels (5 modes, development seed 10, a
        frozen encoder, prior weight 1.0: mIoU 0.059 on training images, 0.717 on the
        box's; docs/pixels.md)."""
        if self.images:
            count = self.config.prior_points if self.frozen_encoder else min(self.config.prior_points,
                                                                               IMAGE_PRIOR_POINTS)
            pool = self.data.distinct if self.prior_images is None else self.prior_images
            pick = torch.randint(len(pool), (count,), generator=self.generator)
            return pool[pick]
        if self.config.prior_on_states:
            pick = torch.randint(len(self.valid_states), (self.config.prior_points,), generator=self.generator)
            return self.valid_states[pick.to(self.device)]
        # drawn on the CPU, where the generator and the box are, then moved
        return (self.low + (self.high - self.low) * torch.rand(
            self.config.prior_points, len(self.low), generator=self.generator)).to(self.device)

    @torch.no_grad()
    def full_losses(self) -> dict[str, np.ndarray]:
        """Every loss term on the whole training set, per hypothesis."""
        out: dict[str, list] = {}
        n = len(self.data)
        for start in range(0, n, self.eval_chunk):
            terms = self._losses(self.config.weights, slice(start, start + self.eval_chunk))
            share = (min(start + self.eval_chunk, n) - start) / n
            for key, value in terms.items():
                out.setdefault(key, []).append(value.cpu().numpy() * share)
        total = {k: np.sum(v, axis=0) for k, v in out.items()}
        if self._uses_outcomes(self.config.weights):
            total["outcome"] = self.data.onsets.loss(self.model).cpu().numpy()
            total["total"] = total["total"] + self.config.weights.outcome * total["outcome"]
        return total

    def _uses_outcomes(self, weights: LossWeights) -> bool:
        """Whether the outcome loss is on: weighted, with perturbations recorded to learn from."""
        return bool(weights.outcome) and self.data.onsets is not None

    @torch.no_grad()
    def label_accuracy(self) -> np.ndarray:
        """``(H,)``: how well each hypothesis's hard mode sequence, judged by the
        feasibility matrix, predicts the trajectories' success labels, balanced
        (:func:`~modeground.metrics.balanced_accuracy`). Early in a race a grounding
        that calls every replay a failure scores the failures' share in plain accuracy (70 %
        of a budget's uniform replays) and can beat every one that has begun to separate
        them; balanced, it scores 0.5. On a balanced set the two are the same."""
        feasibility = self.feasibility.cpu().numpy()
        lengths = self.data.lengths.cpu().numpy()
        labels = self.data.success.cpu().numpy().astype(bool)
        predicted = np.zeros((self.model.config.heads, len(labels)), dtype=bool)
        for start in range(0, len(self.data), self.eval_chunk):
            rows = slice(start, start + self.eval_chunk)
            modes = self.data.log_beliefs(self.model, rows).argmax(-1).cpu().numpy()
            for h in range(len(predicted)):
                predicted[h, rows] = predicted_success(modes[h], feasibility, lengths[rows])
        return np.array([balanced_accuracy(labels, head) for head in predicted])

    def _keep_best(self) -> None:
        """Keeps the hypothesis that best predicts the training labels, lowest loss on ties
        (``race_by="labels"``), or the one with the lowest total training loss
        (``"loss"``): with a few hundred trajectories the label accuracies differ by one or
        two trajectories, while the dynamics loss in the total tells groundings apart."""
        if self.model.config.heads == 1:  # nothing to race
            self.history.append({"epoch": self.epoch, "kept": 0})
            self.kept_head = 0
            return
        losses = self.full_losses()
        accuracy = self.label_accuracy()
        keys = (losses["total"], -accuracy) if self.config.race_by == "labels" else (losses["total"],)
        best = int(np.lexsort(keys)[0])
        self.history.append({"epoch": self.epoch, "race_losses": losses["total"].tolist(),
                             "race_label_accuracy": accuracy.tolist(), "kept": best})
        state = self.optimizer.state_dict()["state"]
        shared = {id(p) for p in self.model.shared_parameters()}
        per_head = [id(p) not in shared for p in self._parameters()]  # a leading dimension of hypotheses
        self._narrow_to(best)
        self.optimizer.load_state_dict({
            "state": {i: {k: (v[best:best + 1].clone() if v.dim() > 0 and per_head[i] else v.clone())
                          for k, v in s.items()} for i, s in state.items()},
            "param_groups": self.optimizer.state_dict()["param_groups"],
        })
        self.kept_head = best

    def _narrow_to(self, head: int) -> None:
        """Keeps hypothesis ``head`` of the classifier and of psi, with a fresh optimizer over them."""
        self.model = self.model.keep_head(head).to(self.device)
        if self.dynamics is not None:
            self.dynamics = self.dynamics.keep_head(head).to(self.device)
        self.optimizer = self._adam()

    # --- resumable state (safetensors + JSON, no pickles) ------------------------------

    def _save_state(self) -> None:
        tensors = {f"model.{k}": v.detach().cpu().contiguous() for k, v in self.model.state_dict().items()}
        if self.dynamics is not None:
            tensors.update({f"dyn.{k}": v.detach().cpu().contiguous() for k, v in self.dynamics.state_dict().items()})
        for i, s in self.optimizer.state_dict()["state"].items():
            for k, v in s.items():
                tensors[f"optim.{i}.{k}"] = torch.as_tensor(v).detach().cpu().contiguous()
        tensors["rng"] = self.generator.get_state()
        with atomic_path(self.workdir / "train_state.safetensors") as tmp:
            save_file(tensors, str(tmp))
        write_json_atomic(self.workdir / "train_state.json", {
            "epoch": self.epoch, "kept_head": self.kept_head, "history": self.history,
            "config": asdict(self.config), "heads": self.model.config.heads, "seconds": self.seconds,
            "data_sha256": self.data_sha256})

    def _load_state(self) -> None:
        meta = json.loads((self.workdir / "train_state.json").read_text())
        config = json_form(self.config)
        saved = _saved_config(meta)
        if saved != config:
            differ = sorted(k for k in saved.keys() | config.keys() if saved.get(k) != config.get(k))
            raise InputError(f"the saved training state was made with other settings (differing: {', '.join(differ)}); "
                             "remove this folder to train afresh, or rerun with the same settings", str(self.workdir))
        if meta.get("data_sha256", self.data_sha256) != self.data_sha256:  # states saved before it was recorded: unchecked
            raise InputError("the saved training state was trained on other trajectories; remove this folder to "
                             "train afresh on these, or rerun with the same data", str(self.workdir))
        tensors = load_file(str(self.workdir / "train_state.safetensors"))
        if meta["kept_head"] is not None:
            self._narrow_to(0)  # the saved weights are the kept head's alone
        weights = {k[6:]: v for k, v in tensors.items() if k.startswith("model.")}
        self.model.load_state_dict(self.model.completed(weights) if self.images else weights)
        if self.dynamics is not None:
            self.dynamics.load_state_dict({k[4:]: v for k, v in tensors.items() if k.startswith("dyn.")})
        state: dict = {}
        for key, value in tensors.items():
            if key.startswith("optim."):
                _, i, name = key.split(".", 2)
                state.setdefault(int(i), {})[name] = value.to(self.device) if name != "step" else value
        self.optimizer.load_state_dict({"state": state, "param_groups": self.optimizer.state_dict()["param_groups"]})
        self.generator.set_state(tensors["rng"])
        self.epoch, self.kept_head, self.history = meta["epoch"], meta["kept_head"], meta["history"]
        self.seconds_before = meta.get("seconds", 0.0)  # states saved before it was recorded: unknown


def _saved_config(meta: dict) -> dict:
    """A ``train_state.json``'s settings as ``json_form`` of a ``TrainConfig``, with the
    defaults of settings added since it was saved."""
    return with_defaults(meta["config"], json_form(TrainConfig()))


def train_classifier(data: TrajectorySet, feasibility: np.ndarray, config: TrainConfig,
                     workdir: str | Path | None = None, resume: bool = False,
                     progress: Callable[[int, dict], None] | None = None,
                     camera: Camera | None = None,
                     controls: TrajectorySet | None = None) -> tuple[ModeClassifier | ImageModeClassifier, dict]:
    """Trains and returns ``(model, summary)``; ``summary`` has the seconds (those of
    earlier sessions too, when resumed) and final losses.

    With ``config.restarts`` R > 1, R independent races (seeds ``seed``, ``seed + 1``, ...)
    each train to the end, in ``workdir/restart_r``, and the one with the lowest final
    training loss is kept. Why: at the race a hypothesis that merged two modes can lead
    every other of its seed (Square, history/manipulation-measurements.md), though the
    right grounding ends lower; another seed's race finds it. ``progress`` counts epochs
    over all restarts. A frozen keypoint encoder is pretrained once, by restart 0, and
    shared: the restarts differ in their heads. Why: pretraining is most of a frozen
    encoder's training time (minutes on robosuite's images), and the heads' training is
    where runs on the same keypoints part (docs/pixels.md). Resumed, a one-restart state
    in ``workdir`` serves as restart 0, and restart 0's state as the one-restart training
    (:func:`_reuse_state`). ``camera``:
    train on its images of the states instead (see :class:`Trainer`), rendered once into
    ``workdir/frames.h5`` for every restart. The schedule is
    ``config.for_trajectories(len(data))``'s; ``progress`` counts in ``config``'s epochs
    all the same. ``controls``: as for :class:`Trainer`."""
    stretched = config.for_trajectories(len(data))
    if progress is not None and stretched is not config:
        progress = _in_epochs_of(config.epochs / stretched.epochs, progress)
    config = stretched
    if config.restarts == 1:
        if resume and workdir:
            _reuse_state(Path(workdir) / "restart_0", Path(workdir), config)
        return _train_once(data, feasibility, config, workdir, resume, progress, camera, controls=controls)
    runs = []
    frozen = camera is not None and config.image_encoder == "keypoints"
    for r in range(config.restarts):
        tick = (lambda epoch, stats, done=r * config.epochs: progress(done + epoch, stats)) if progress else None
        restart = replace(config, seed=config.seed + r, restarts=1)
        directory = Path(workdir) / f"restart_{r}" if workdir else None
        if resume and directory and r == 0:
            _reuse_state(Path(workdir), directory, restart)
        frames = Path(workdir) / "frames.h5" if workdir else None
        shared = runs[0][0].encoder.state_dict() if runs and frozen else None
        runs.append(_train_once(data, feasibility, restart, directory, resume, tick, camera, frames, controls, shared))
    losses = [summary["final_losses"]["total"] for _, summary in runs]
    kept = int(np.argmin(losses))
    model, summary = runs[kept]
    summary = {**summary, "train_seconds": sum(s["train_seconds"] for _, s in runs), "kept_restart": kept,
               "restarts": [{"seed": config.seed + r, "final_loss": loss} for r, loss in enumerate(losses)]}
    return model, summary


def _in_epochs_of(scale: float, progress: Callable[[float, dict], None]) -> Callable[[int, dict], None]:
    """``progress`` told a stretched schedule's epochs in the given schedule's (``scale`` of each)."""
    return lambda epoch, stats: progress(epoch * scale, stats)


def _reuse_state(source: Path, target: Path, config: TrainConfig) -> None:
    """Copies the training state saved in ``source`` to ``target`` where ``target`` has none
    and ``source``'s was made with ``config``. A one-restart training and restart 0 of
    several are the same run (seed and settings), so changing ``restarts`` in a folder
    keeps that work instead of repeating it."""
    if (target / "train_state.json").is_file() or not (source / "train_state.json").is_file():
        return
    if _saved_config(json.loads((source / "train_state.json").read_text())) != json_form(config):
        return  # made otherwise: target trains afresh, as with no state at all
    for name in ("train_state.safetensors", "train_state.json"):  # the json last: it marks a state complete
        with atomic_path(target / name) as tmp:
            shutil.copyfile(source / name, tmp)


def _train_once(data: TrajectorySet, feasibility: np.ndarray, config: TrainConfig, workdir: str | Path | None,
                resume: bool, progress: Callable[[int, dict], None] | None,
                camera: Camera | None = None, frames: Path | None = None, controls: TrajectorySet | None = None,
                encoder: dict[str, torch.Tensor] | None = None) -> tuple[ModeClassifier | ImageModeClassifier, dict]:
    trainer = Trainer(data, feasibility, config, workdir, camera=camera, frames=frames, controls=controls,
                      encoder=encoder)
    model = trainer.run(resume=resume, progress=progress)
    seconds = trainer.seconds  # as saved with the last state: the losses below are a report
    final = {k: float(v[0]) for k, v in trainer.full_losses().items()}
    summary = {"train_seconds": seconds, "epochs": trainer.epoch,
               "final_losses": final, "history": trainer.history, "device": str(trainer.device)}
    if trainer.data.onsets is not None:
        with torch.no_grad():
            summary["outcome_rates"] = trainer.data.onsets.rates(trainer.model)
    return model.cpu(), summary
