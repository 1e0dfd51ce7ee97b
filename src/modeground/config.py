"""The run loop's settings (:func:`modeground.run.run`): one typed source of defaults,
which the command line reads its own from."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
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


AIMS = ("boundary", "uncertainty")
MEASURES = ("auto", "outcome", "disagreement", "entropy")
AIM_INPUTS = ("observations", "states")
SAMPLINGS = {"uniform": None, "active": "uncertainty", "boundary": "boundary"}  # --sampling -> ProbeRounds.aim


@dataclass(frozen=True)
class ProbeRounds:
    """Rounds of replays aimed by a grounding trained on the replays so far (beyond the
    paper). ``aim``: ``"boundary"``, at the trained grounding's boundaries
    (:meth:`Domain.probes`); ``"uncertainty"``, where a committee of hypotheses is least
    sure by ``measure`` (:mod:`modeground.grounding.uncertainty`): of a replay's outcome
    (``"outcome"``, where the domain foresees its replays' states,
    :meth:`Domain.foresee`), or of the modes it passes (``"disagreement"``, ``"entropy"``,
    :meth:`Domain.uncertain_replays`); ``"auto"``: outcome where the domain foresees,
    else disagreement; ``pool``: the outcome measure's candidates per replay kept.
    ``training``: ``"fine_tune"`` trains first and fine-tunes after each round
    (``fine_tune`` settings; boundary aims only); ``"retrain"`` trains a model on what
    there is before each round to aim it, and the final model on everything. ``budget``:
    each round's replays (None: as many as the domain's probes make). ``aim_on``: what the
    grounding that aims each round reads: the run's own observations (images, on an image
    run), or ``"states"``, the domain's state features, so that an image run trains its CNN
    once, on every round's replays (``"retrain"`` rounds only)."""

    rounds: int = 0
    training: Literal["fine_tune", "retrain"] = "retrain"
    budget: ReplayBudget | None = None
    fine_tune: RefineConfig = field(default_factory=RefineConfig)
    aim: Literal["boundary", "uncertainty"] = "boundary"
    measure: Literal["auto", "outcome", "disagreement", "entropy"] = "auto"
    pool: int = 20
    aim_on: Literal["observations", "states"] = "observations"

    def __post_init__(self) -> None:
        if self.aim not in AIMS:
            raise InputError(f"probe rounds aimed by {self.aim!r}; expected one of {', '.join(AIMS)}")
        if self.measure not in MEASURES:
            raise InputError(f"option '--uncertainty' is {self.measure!r}; expected one of {', '.join(MEASURES)}")
        if self.aim_on not in AIM_INPUTS:
            raise InputError(f"option '--aim-on' is {self.aim_on!r}; expected one of {', '.join(AIM_INPUTS)}")
        if self.aim_on == "states" and self.rounds and self.training != "retrain":
            raise InputError("rounds aimed by a state classifier train it before each round; expected a '--budget' "
                             "split by '--sampling boundary' or 'active'")
        if self.aim == "uncertainty" and self.rounds and self.training != "retrain":
            raise InputError("rounds aimed by uncertainty retrain their aiming committee each round; "
                             "expected training 'retrain'")


@dataclass(frozen=True)
class RunConfig:
    """The run loop's settings; with the domain's own (:meth:`Domain.settings`) they are
    everything needed to rerun a result, and ``config.json`` holds both.

    ``demos_file``: demonstrations read from a file instead of recorded;
    ``train_on_demos``: the demonstrations are trained on with the replays, as the
    successful trajectories they are; ``test``: held-out
    replays whose label accuracy is reported; ``spec_file``: a task spec to use instead of
    asking the LLM; ``ablations``: the methods trained beside GLiDE; ``heldout_demos``:
    demonstrations no replay came from, made from another seed, on which every method's
    mode accuracy is measured too (where the domain has ground truth); ``workers``: replay
    processes, run by ``executor`` (``serial``, ``process`` or ``ray``; ``address``: a Ray
    cluster's; :class:`~modeground.execute.Executor`); ``part_size``: replays per part
    file of a resumable stage; ``budget``: the total that :func:`with_budget` split into
    ``replays`` and ``probes``, for the record; ``aimed_limit``: under a budget, the most of
    its first round the domain's aimed replays may take (:meth:`Domain.aimed_replays`; the
    uniform replays are the rest; None: no budget, the domain's own count)."""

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
    heldout_demos: int = 0
    workers: int = 1
    executor: str = "process"
    address: str | None = None
    part_size: int = 16
    budget: int | None = None  # the oracle calls of training replays, as with_budget split them (None: not set)
    aimed_limit: int | None = None


# The most of a budget the domain's aimed replays take: Square's default run's own share (80 of
# 280); at 100 calls 0.2 and 0.4 tie on development seeds 100-102 (docs/label-efficiency.md).
AIMED_SHARE = 0.3


def with_budget(config: RunConfig, budget: int, sampling: str = "uniform", rounds: int = 3,
                first_share: float = 0.4, aimed_share: float = AIMED_SHARE) -> RunConfig:
    """``config`` spending ``budget`` oracle calls on training replays, every one kept: all in
    one round drawn before any training (``sampling="uniform"``), or ``first_share`` of them
    there and the rest in ``rounds`` equal rounds aimed where a committee is unsure
    (``"active"``) or at the boundaries (``"boundary"``; see :class:`ProbeRounds`), the
    first round taking the remainder. The domain's aimed replays (:meth:`Domain.aimed_replays`)
    take up to ``aimed_share`` of the budget out of the first round, the domain's uniform
    perturbations the rest. The held-out test replays are not part of it."""
    if sampling not in SAMPLINGS:
        raise InputError(f"option '--sampling' is {sampling!r}; expected one of {', '.join(SAMPLINGS)}")
    if sampling == "uniform":
        first, probes = budget, replace(config.probes, rounds=0)
    else:
        first = max(1, round(budget * first_share))
        per_round = (budget - first) // rounds
        if per_round < 1:
            raise InputError(f"a budget of {budget} oracle calls leaves no replay for each of {rounds} rounds "
                             f"after the first {first}; expected a larger '--budget'")
        first = budget - per_round * rounds
        probes = replace(config.probes, rounds=rounds, training="retrain", aim=SAMPLINGS[sampling],
                         budget=ReplayBudget(count=per_round))
    return replace(config, replays=ReplayBudget(count=first), probes=probes, budget=budget,
                   aimed_limit=min(round(budget * aimed_share), first - 1))
