"""The run loop's settings (:func:`modeground.run.run`): one typed source of defaults,
which the command line reads its own from."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from modeground.errors import InputError
from modeground.grounding.refine import RefineConfig
from modeground.grounding.train import TrainConfig
from modeground.llm.planner import LLMConfig


@dataclass(frozen=True)
class ReplayBudget:
    """How many labelled replays a stage keeps: ``count`` replays as they come, or
    ``successes`` and ``failures`` of each, drawn ``batch`` at a time, the surplus of the
    more frequent outcome left out (every replay is still an oracle call)."""

    count: int | None = None
    successes: int = 0
    failures: int = 0
    batch: int = 2000

    def __post_init__(self) -> None:
        if self.count is None and (self.successes < 1 or self.failures < 1):
            raise InputError(f"a replay budget of {self.successes} successes and {self.failures} failures; "
                             "expected at least one of each (training needs both labels), or a count")
        if self.count is not None and self.count < 1:
            raise InputError(f"a replay budget of {self.count} replays; expected at least 1")


@dataclass(frozen=True)
class ProbeRounds:
    """Rounds of replays aimed at a trained grounding's boundaries (beyond the paper; the
    domain says where: :meth:`Domain.probes`). ``training``: ``"fine_tune"`` trains first
    and fine-tunes after each round (``fine_tune`` settings); ``"retrain"`` trains a model
    on what there is before each round to aim it, and the final model on everything.
    ``budget``: each round's replays (None: as many as the domain's probes make)."""

    rounds: int = 0
    training: Literal["fine_tune", "retrain"] = "retrain"
    budget: ReplayBudget | None = None
    fine_tune: RefineConfig = field(default_factory=RefineConfig)


@dataclass(frozen=True)
class RunConfig:
    """The run loop's settings; with the domain's own (:meth:`Domain.settings`) they are
    everything needed to rerun a result, and ``config.json`` holds both.

    ``demos_file``: demonstrations read from a file instead of recorded;
    ``train_on_demos``: the demonstrations are trained on with the replays, as the
    successful trajectories they are; ``test``: held-out
    replays whose label accuracy is reported; ``spec_file``: a task spec to use instead of
    asking the LLM; ``ablations``: the methods trained beside GLiDE; ``workers``: replay
    processes; ``part_size``: replays per part file of a resumable stage."""

    seed: int = 0
    demos: int = 6
    demos_file: str | None = None
    train_on_demos: bool = True
    replays: ReplayBudget = field(default_factory=lambda: ReplayBudget(count=200))
    test: ReplayBudget | None = None
    probes: ProbeRounds = field(default_factory=ProbeRounds)
    train: TrainConfig = field(default_factory=TrainConfig)
    llm: LLMConfig = field(default_factory=LLMConfig)
    spec_file: str | None = None
    ablations: tuple[str, ...] = ()
    workers: int = 1
    part_size: int = 16
