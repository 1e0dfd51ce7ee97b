"""The paper's ablations (Fig. 4 c-e) as changes to the data, the spec or the loss weights."""

from __future__ import annotations

from dataclasses import replace

from modeground.data import TrajectorySet
from modeground.errors import InputError
from modeground.grounding.train import TrainConfig
from modeground.spec import TaskSpec

ABLATIONS = ("no_counterfactual", "wrong_feasibility", "no_prediction_losses", "kmeans")


def check_ablation(name: str | None) -> None:
    if name is not None and name not in ABLATIONS:
        raise InputError(f"option '--ablation' is {name!r}; expected one of {', '.join(ABLATIONS)}")


def ablate(name: str | None, spec: TaskSpec, data: TrajectorySet,
           config: TrainConfig) -> tuple[TaskSpec, TrajectorySet, TrainConfig]:
    """What the learner sees under ablation ``name`` (``None``: the full method)."""
    check_ablation(name)
    if name == "no_counterfactual":  # successful replays only
        return spec, data.subset(data.success), config
    if name == "wrong_feasibility":  # the plan misses one mode
        return spec.with_modes_dropped(1), data, config
    if name == "no_prediction_losses":  # init/final cross-entropy only
        weights = replace(config.weights, success=0.0, failure=0.0)
        return spec, data, replace(config, weights=weights, success_weight_start=None)
    return spec, data, config
