"""The grounding defaults and the data layout that arm domains share (robosuite, Meta-World)."""

from __future__ import annotations

from typing import Callable

import numpy as np

from modeground.data import TrajectorySet
from modeground.errors import InputError
from modeground.grounding.losses import LossWeights
from modeground.grounding.train import TrainConfig
from modeground.manipulation.paths import (
    GRIPPER_TRAVEL_STEPS,
    motion_onset,
    pick_uncertain,
    plan_replays,
    release_onset,
    stop_onset,
)

UNCERTAIN_POOL = 10  # uniform candidates drawn per replay that active sampling keeps
ABLATIONS = ("no_outcome_loss", "no_dynamics", "no_dynamics_state", "no_prediction_losses", "no_feature_selection",
             "kmeans")  # Table 2, and the beyond-the-paper terms


def manipulation_train_config(push_releases: int = 0) -> TrainConfig:
    """The training defaults for manipulation (history/manipulation-measurements.md): the dynamics loss
    (lambda_d 15; 10 before replays ended at success, "Replays end when the task is done")
    places the reach/contact boundary that no success label constrains;
    the outcome loss places the modes where letting go succeeds, at weight 3 where the
    run trains on push releases (``push_releases`` per demonstration), whose outcomes must
    outweigh the dynamics term's pull on the placing boundary, else 1; the initial-mode
    prior on training states keeps unconstrained states in mode 0; a failure may end
    outside the final mode (a dropped object); the race keeps the hypothesis with the
    lowest training loss, dynamics and outcomes included; two restarts, the lower final
    loss kept, since a race can keep a merged grounding (history/manipulation-measurements.md,
    "Restarts"; a third restart kept a shifted grounding on Can 1: "Push releases on by default for Square")."""
    return TrainConfig(epochs=200, race_epochs=30, anneal_epochs=30, batch_size=50, failures_keep_final=False,
                       prior_on_states=True, race_by="loss", restarts=2,
                       weights=LossWeights(success=300.0, failure=1.0, init_final=1.0, dynamics=15.0,
                                           initial_mode_prior=0.3, outcome=3.0 if push_releases else 1.0))


def trajectory_set(feature_names: tuple[str, ...], episodes: list, travel_steps: int = GRIPPER_TRAVEL_STEPS,
                   motions: bool = False, stops: bool = False) -> TrajectorySet:
    """Episodes (each with ``features (T, D)`` in ``feature_names`` order, ``success``,
    and what :func:`~modeground.manipulation.paths.release_onset` reads) as a trajectory
    set: padded to the longest episode by repeating each last row, ``lengths`` marking the
    real steps, a gripper release's onset recorded for the outcome loss (``travel_steps``:
    the gripper's time to close, as :func:`~modeground.manipulation.paths.release_onset` reads it);
    with ``motions``, a detour's or impulse's onset too (:func:`~modeground.manipulation.paths.motion_onset`);
    with ``stops``, where a ``stop`` replay came to rest (:func:`~modeground.manipulation.paths.stop_onset`)."""
    lengths = np.array([len(e) for e in episodes], dtype=np.int64)
    states = np.zeros((len(episodes), lengths.max(), len(feature_names)), dtype=np.float32)
    for i, episode in enumerate(episodes):
        states[i, :len(episode)] = episode.features
        states[i, len(episode):] = episode.features[-1]
    success = np.array([e.success for e in episodes], dtype=bool)
    onsets = [release_onset(e, travel_steps) for e in episodes]
    if motions:
        onsets = [onset if onset[0] else motion_onset(e) for onset, e in zip(onsets, episodes)]
    if stops:
        onsets = [onset if onset[0] else stop_onset(e) for onset, e in zip(onsets, episodes)]
    return TrajectorySet(states, success, lengths, feature_names, tuple(kind for kind, _, _ in onsets),
                         np.array([span for _, *span in onsets], dtype=np.int64).reshape(-1, 2))


def padded_actions(episodes: list) -> np.ndarray:
    """``(N, T, A) float32``: each episode's ``actions (T_i, A)``, zeros past its end."""
    lengths = [len(e.actions) for e in episodes]
    actions = np.zeros((len(episodes), max(lengths), episodes[0].actions.shape[1]), dtype=np.float32)
    for i, episode in enumerate(episodes):
        actions[i, :lengths[i]] = episode.actions
    return actions


def successful_demonstrations(attempt: Callable[[int], object], count: int, who: str, max_tries: int = 3) -> list:
    """The first ``count`` successful episodes of ``attempt(0)``, ``attempt(1)``, ...; a clear
    error naming ``who`` (the demonstrator) after ``max_tries * count`` attempts."""
    demos, tries = [], 0
    while len(demos) < count:
        if tries >= max_tries * count:
            raise InputError(f"{who} succeeded {len(demos)} times in {tries} attempts")
        episode = attempt(tries)
        tries += 1
        if episode.success:
            demos.append(episode)
    return demos


def require_successful(demos: list, path) -> list:
    """``demos`` read from the file ``path``, refused with the first one marked failed."""
    failed = [i for i, d in enumerate(demos) if not d.success]
    if failed:
        raise InputError(f"data/demo_{failed[0]} is marked failed; demonstrations must all succeed", str(path))
    return demos


def aim_by_uncertainty(paths: list, demos: TrajectorySet, uncertainty: Callable, table_z: float,
                       config) -> Callable:
    """Active sampling for an arm domain: uniform replays of ``paths`` drawn ``UNCERTAIN_POOL``
    times over, of which those acting where ``uncertainty(states)`` is largest on the
    demonstrations (``demos``, laid out as the domain lays them out) are kept
    (:func:`~modeground.manipulation.paths.pick_uncertain`); a function ``(count, rng) -> draws``."""
    per_step = uncertainty(demos.states)
    per_demo = [per_step[i, :length] for i, length in enumerate(demos.lengths)]
    return lambda count, rng: pick_uncertain(plan_replays(paths, count * UNCERTAIN_POOL, table_z, config, rng),
                                             per_demo, count, rng)
