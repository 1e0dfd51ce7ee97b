"""The paper's ablations as changes to the data, the spec or the loss weights (Fig. 4 c-e,
Table 2) and the k-means baseline; a domain says which of them it runs by default
(``Domain.ablations``)."""

from __future__ import annotations

from dataclasses import replace

from modeground.data import TrajectorySet
from modeground.errors import InputError
from modeground.grounding.train import TrainConfig
from modeground.spec import TaskSpec

ALL_ABLATIONS = ("no_counterfactual", "wrong_feasibility", "no_prediction_losses", "no_outcome_loss", "no_dynamics",
                 "no_dynamics_state", "no_feature_selection", "kmeans", "states")
# "states": in a run on images, the classifier on the states instead (fit_grounding leaves its camera out)


def check_ablation(name: str | None) -> None:
    if name is not None and name not in ALL_ABLATIONS:
        raise InputError(f"option '--ablation' is {name!r}; expected one of {', '.join(ALL_ABLATIONS)}")


def ablate(name: str | None, spec: TaskSpec, data: TrajectorySet,
           config: TrainConfig) -> tuple[TaskSpec, TrajectorySet, TrainConfig]:
    """What the learner sees under ablation ``name`` (``None``: the full method)."""
    check_ablation(name)
    if name == "no_counterfactual":  # successful replays only
        return spec, data.subset(data.success), config
    if name == "wrong_feasibility":  # the plan misses one mode
        return spec.with_modes_dropped(1), data, config
    if name == "no_prediction_losses":  # no label at all: init/final (and dynamics, where used) only
        weights = replace(config.weights, success=0.0, failure=0.0, outcome=0.0)
        return spec, data, replace(config, weights=weights, success_weight_start=None)
    if name == "no_outcome_loss":  # the paper's losses: no outcome loss
        return spec, data, replace(config, weights=replace(config.weights, outcome=0.0))
    if name == "no_dynamics":
        return spec, data, replace(config, weights=replace(config.weights, dynamics=0.0))
    if name == "no_dynamics_state":  # the paper's psi, of the state's last change alone (no state, no controls)
        return spec, data, replace(config, dynamics_sees_state=False, dynamics_controls=())
    if name == "no_feature_selection":  # every available feature
        return replace(spec, features=(), goals=()), data, config
    return spec, data, config
