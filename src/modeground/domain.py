"""What a domain gives modeground: the one protocol every environment implements.

GLiDE needs little of an environment: the task in words and the features a state is
described by (what the LLM is asked about), successful demonstrations, a way to replay
a demonstration under a counterfactual perturbation and say whether the task then
succeeded, and, for evaluation only, the true modes. :class:`Domain` is that list; the run
loop (:mod:`modeground.run`) does the rest, the same for every domain.

Records and draws are the domain's own types. ``records`` are demonstrations or
replays as the domain keeps them (2D navigation: a :class:`~modeground.data.TrajectorySet`;
robosuite: a list of simulated episodes); ``draws`` are perturbations drawn up front
(any sequence that can be sliced: the executor hands slices of it to worker processes).
Everything random is drawn in the run's process from the generator the loop passes, so
a replay depends on its draw alone, never on which worker ran it or what ran before.

Ground truth lives behind :meth:`Domain.ground_truth`, which only the run loop's
evaluation step calls; a domain without ground truth returns None and still trains, and
is scored by the label accuracy of its held-out replays.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from modeground.data import TrajectorySet
from modeground.errors import InputError
from modeground.frames import Camera
from modeground.grounding.train import TrainConfig
from modeground.spec import TaskSpec


@dataclass(frozen=True)
class Feature:
    """A named state feature: ``width`` columns, named ``name`` (width 1) or
    ``name[0]`` .. ``name[width-1]`` in a :class:`~modeground.data.TrajectorySet`."""

    name: str
    description: str = ""
    width: int = 1

    @property
    def columns(self) -> tuple[str, ...]:
        return (self.name,) if self.width == 1 else tuple(f"{self.name}[{i}]" for i in range(self.width))


def column_names(features: Sequence[Feature]) -> tuple[str, ...]:
    """Every column's name, in the order the features list them."""
    return tuple(name for feature in features for name in feature.columns)


class GroundTruth(ABC):
    """The true modes, for evaluation only: nothing that trains sees this object."""

    num_modes: int

    @abstractmethod
    def modes(self, records) -> np.ndarray:
        """``(N, T) int64`` true modes of ``records``, laid out as :meth:`Domain.trajectories`
        lays them out (-1 past each one's end)."""

    def metrics(self, predict: Callable[[np.ndarray], np.ndarray]) -> dict[str, float]:
        """The domain's own measures of a grounding; ``predict(states: (..., D)) -> (...)``
        takes states in the domain's full feature layout."""
        return {}

    def uncertainty_maps(self, uncertainty: Callable[[np.ndarray], np.ndarray]) -> dict[str, np.ndarray]:
        """How unsure the grounding is (``uncertainty(states: (..., D)) -> (...)``, its
        predictive entropy) over the domain's own evaluation states, by name (2D navigation:
        its evaluation grid); saved in the run's ``uncertainty.npz`` and given to
        :meth:`plots`. None by default."""
        return {}

    def plots(self, out: Path, demos, predictions: dict[str, Callable[[np.ndarray], np.ndarray]],
              metrics: dict[str, dict], replays: TrajectorySet, maps: dict[str, np.ndarray] | None = None) -> None:
        """The domain's own figures of each method's grounding (``predictions``: method name
        -> predict, as for :meth:`metrics`; ``maps``: GLiDE's :meth:`uncertainty_maps`),
        written into ``out``."""


class Domain(ABC):
    """A task and its environment, as GLiDE needs them. Subclass it, fill in the abstract
    methods, and give an instance to :func:`modeground.run.run` (or register a factory in
    :mod:`modeground.domains` for the ``modeground run`` command)."""

    name: str = "domain"
    description: str = ""                     # the task in words, as the LLM is asked for its plan
    features: tuple[Feature, ...] = ()        # every feature a state holds, in column order
    perturbations: tuple[str, ...] = ()       # the kinds of counterfactual perturbation it replays
    record_suffix: str = ".npz"               # the file type of save_records/load_records
    # what '--ablations all' trains beside GLiDE: by default the paper's Fig. 4 c-e and k-means
    ablations: tuple[str, ...] = ("no_counterfactual", "wrong_feasibility", "no_prediction_losses", "kmeans")
    evaluation_settings: tuple[str, ...] = ()  # keys of settings() a rerun may change: they act after training
    foresees_replays: bool = False            # whether foresee() knows a replay's states before it is replayed
    control_hz: float = 10.0                  # steps per second of a demonstration (exported datasets' fps)
    action_names: tuple[str, ...] = ()        # the columns of actions(), where the records hold actions

    @property
    def feature_names(self) -> tuple[str, ...]:
        return column_names(self.features)

    # --- demonstrations -----------------------------------------------------------------

    @abstractmethod
    def demonstrations(self, count: int, seed: int) -> Any:
        """``count`` successful demonstrations (records), made from ``seed``."""

    def load_demonstrations(self, path: Path) -> Any:
        """Demonstrations (records) from a user's file."""
        raise InputError(f"the {self.name} domain reads no demonstration files", str(path))

    # --- counterfactual replays ---------------------------------------------------------

    @abstractmethod
    def draw_replays(self, demos, count: int, rng: np.random.Generator) -> Sequence:
        """``count`` perturbations of the demonstrations, drawn from ``rng``."""

    def aimed_replays(self, demos, seed: int, limit: int | None = None) -> dict[str, Sequence]:
        """Replays aimed where uniform perturbations seldom reach, drawn before any training,
        by stage name (robosuite: releases pushed aside at the end of each hold); each is
        trained on with the replays. ``limit``: the most of them a budget affords (None: the
        domain's own count). None by default."""
        return {}

    def probes(self, predict: Callable[[np.ndarray], np.ndarray], spec: TaskSpec,
               demos) -> Callable[[int | None, np.random.Generator], Sequence]:
        """How to aim replays at a trained grounding's boundaries (``predict`` as for
        :meth:`GroundTruth.metrics`): a function ``(count, rng) -> draws`` (``count`` None
        lets the domain decide how many). Only a run with probe rounds asks."""
        raise InputError(f"the {self.name} domain has no probes; run it with 0 probe rounds")

    def foresee(self, demos, draws: Sequence) -> TrajectorySet:
        """The states replaying ``draws`` will visit, laid out as :meth:`trajectories` lays
        them out (success unknown: all False), in a domain that knows them before the
        replay (:attr:`foresees_replays`: a kinematic domain, 2D navigation). Active
        sampling's outcome measure needs them."""
        raise InputError(f"the {self.name} domain cannot foresee a replay's states")

    def uncertain_replays(self, uncertainty: Callable[[np.ndarray], np.ndarray], spec: TaskSpec,
                          demos) -> Callable[[int | None, np.random.Generator], Sequence]:
        """How to aim replays where a grounding is unsure: ``uncertainty(states: (..., D)) ->
        (...)`` (states in the domain's full layout; larger: less sure) gives a function
        ``(count, rng) -> draws``. Only a run whose probe rounds aim by uncertainty asks."""
        raise InputError(f"the {self.name} domain cannot aim replays by uncertainty; use another '--sampling'")

    @abstractmethod
    def replay(self, demos, draws: Sequence) -> Any:
        """The records of replaying each draw, each labelled with the task's success.
        Runs in worker processes: it may keep a simulator per process, and must give the
        same records for the same draws whatever ran before."""

    def join(self, parts: list) -> Any:
        """One record collection of several (in order)."""
        return [record for part in parts for record in part]

    def select(self, records, index: np.ndarray) -> Any:
        """The records at ``index`` (an integer array), in its order."""
        return [records[i] for i in index]

    @abstractmethod
    def trajectories(self, records) -> TrajectorySet:
        """What the grounding is trained on: ``states (N, T, D)`` in :attr:`feature_names`
        order, ``success (N,)``, ``lengths``, and where known the perturbation of each."""

    def actions(self, records) -> np.ndarray | None:
        """``(N, T, A) float32``: the action each step of the records took, laid out as
        :meth:`trajectories` lays out their states (zeros past each end), in the columns
        :attr:`action_names`; None where the records hold none. Exported datasets carry them."""
        return None

    @abstractmethod
    def save_records(self, records, path: Path) -> None:
        """Writes records atomically (see :func:`modeground.io.atomic_path`)."""

    @abstractmethod
    def load_records(self, path: Path) -> Any:
        """Reads what :meth:`save_records` wrote."""

    # --- evaluation and defaults --------------------------------------------------------

    def ground_truth(self) -> GroundTruth | None:
        """The true modes, for evaluation only; None where the domain has none."""
        return None

    def check_plan(self, spec: TaskSpec) -> None:
        """Refuses a plan that cannot describe this task (for example, of the wrong size)."""
        truth = self.ground_truth()
        if truth is not None and spec.num_modes != truth.num_modes:
            raise InputError(f"the plan has {spec.num_modes} modes, but the ground truth of the {self.name} "
                             f"task has {truth.num_modes}")

    def train_config(self) -> TrainConfig:
        """The training defaults that suit this domain's data."""
        return TrainConfig()

    def camera(self) -> Camera | None:
        """What renders the states as the images the grounding classifier reads, where the
        run classifies images (2D navigation's ``--observations image``); None: it reads
        the states. A run on images also trains the ``states`` ablation beside it."""
        return None

    def save_task(self, out: Path) -> None:
        """Writes into the run folder ``out`` whatever a reader needs to know the task (2D
        navigation: its ``task.json``). Nothing by default."""

    def settings(self) -> dict:
        """The domain's own settings, as JSON holds them: written to ``config.json`` and
        compared when a run folder is reused."""
        return {}

    def extra_results(self, run) -> dict:
        """Further results after the grounding is evaluated (2D navigation: its policies);
        ``run`` is the :class:`modeground.run.RunState`."""
        return {}


class TrajectoryDomain(Domain):
    """A domain whose records are trajectory sets (:class:`~modeground.data.TrajectorySet`),
    kept as ``.npz`` trajectory files: all a domain with states it can compute in arrays needs
    (2D navigation; the README's own-domain example)."""

    record_suffix = ".npz"

    def join(self, parts: list[TrajectorySet]) -> TrajectorySet:
        return TrajectorySet.concatenate(parts)

    def select(self, records: TrajectorySet, index: np.ndarray) -> TrajectorySet:
        return records.subset(index)

    def trajectories(self, records: TrajectorySet) -> TrajectorySet:
        return records

    def save_records(self, records: TrajectorySet, path: Path) -> None:
        records.save(path)

    def load_records(self, path: Path) -> TrajectorySet:
        return TrajectorySet.load(path)
