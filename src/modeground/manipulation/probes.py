"""Targeted releases (beyond the paper) for any arm domain: where uniform perturbations seldom let go.

- *Push releases at the end of the hold* (:func:`plan_push_releases`): ``push+release``
  replays begun in the last steps before each demonstration lets go. Letting go there
  on the path succeeds on both sides of a boundary such as "the nut is around the peg";
  letting go while pushed aside succeeds only where something other than the hand holds
  the object in place, so their outcomes tell the outcome loss where a placing mode
  begins (history/manipulation-measurements.md, "Push releases").
- *Release probes at the grounding's own boundaries* (:func:`plan_release_probes`):
  uniform gripper toggles seldom let go of the object near the step where a mode such as
  "aligned over the peg" begins, so the outcome loss places that boundary from a handful
  of releases far from it. A probe round takes the trained classifier's modes of each
  demonstration and, around every mode change that falls where the demonstration holds
  the object, replays releases (``gripper`` toggles) begun a few steps either side; their
  outcomes then tell the next training where letting go starts to succeed
  (history/manipulation-measurements.md, "Release probes").
- *Replays aimed by uncertainty* (:func:`modeground.manipulation.paths.pick_uncertain`, active sampling): uniform
  perturbations drawn in surplus, of which those whose span covers the demonstration
  steps the grounding is least sure of are kept. Where a perturbation sends the hand
  cannot be known before it is simulated; when it acts along the demonstration can.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from modeground.manipulation.paths import GRIPPER_TRAVEL_STEPS, Path, Perturbation, ReplayConfig, draw_push_release


@dataclass(frozen=True)
class ProbeConfig:
    """``push_releases`` per demonstration, begun uniformly in the last ``push_window``
    steps of its hold (0: none); in each round of release probes (the run's
    ``probes.rounds``), ``per_boundary`` releases per mode change of each demonstration,
    begun uniformly within ``half_width`` control steps of it; with ``final_stops``, as many
    ``stop`` replays around its change into the mode it ends in, halted within
    ``half_width`` path steps of it (whether the task is done where the execution stops
    says where the final mode begins)."""

    per_boundary: int = 3
    half_width: int = 15
    push_releases: int = 0
    push_window: int = 30
    final_stops: bool = False


def held_span(path: Path, travel_steps: int = GRIPPER_TRAVEL_STEPS) -> tuple[int, int]:
    """The first and last control step at which a toggle lets go of the gripped object as
    :func:`~modeground.manipulation.paths.release_onset` reads it: from ``travel_steps``
    (the gripper's time to close) after the demonstration's close command to its last
    closed step; ``(0, -1)`` if it never closes."""
    closed = np.flatnonzero(path.gripper > 0)
    if not len(closed):
        return 0, -1
    return int(closed[0]) + travel_steps, int(closed[-1])


def mode_changes(modes: np.ndarray) -> np.ndarray:
    """``modes: (T,) int`` -> the steps ``t`` whose mode differs from step ``t - 1``'s."""
    return np.flatnonzero(modes[1:] != modes[:-1]) + 1


def plan_release_probes(paths: list[Path], modes: np.ndarray, config: ProbeConfig, toggle_steps: tuple[int, int],
                        seed, count: int | None = None,
                        travel_steps: int = GRIPPER_TRAVEL_STEPS) -> list[tuple[int, Perturbation]]:
    """(demo index, perturbation) pairs: ``config.per_boundary`` releases around each mode
    change inside the demonstration's :func:`held_span`, their starts clipped to it, and
    with ``config.final_stops`` as many stops around its change into its last mode (or
    ``count`` in all, shared as evenly as they go, the remainder at random changes).

    ``modes: (N, T) int`` the classifier's modes of the demonstrations (padding past each
    path's length is ignored); ``toggle_steps``: the range of a toggle's length, as in
    ``ReplayConfig.gripper_steps``; ``seed``: anything ``np.random.default_rng`` takes;
    ``travel_steps`` as for :func:`held_span`."""
    rng = np.random.default_rng(seed)
    targets = []  # (demo, change, first, last, kind): probes of kind begun in [first, last] around change
    for demo, path in enumerate(paths):
        first, last = held_span(path, travel_steps)
        demo_modes = np.asarray(modes[demo, :len(path)])
        changes = mode_changes(demo_modes)
        targets += [(demo, change, first, last, "gripper") for change in changes if first <= change <= last]
        into_last = [change for change in changes if demo_modes[change] == demo_modes[-1]]
        if config.final_stops and into_last:
            targets.append((demo, into_last[-1], 1, len(path) - 2, "stop"))
    if count is None:
        per_target = np.full(len(targets), config.per_boundary)
    else:
        each, remainder = divmod(count, max(1, len(targets)))
        per_target = np.full(len(targets), each)
        per_target[rng.permutation(len(targets))[:remainder]] += 1
    plan = []
    for (demo, change, first, last, kind), probes in zip(targets, per_target):
        for _ in range(probes):
            start = int(np.clip(rng.integers(change - config.half_width, change + config.half_width + 1),
                                first, last))
            plan.append((demo, Perturbation(kind="stop", start=start) if kind == "stop" else Perturbation(
                kind="gripper", toggle_start=start, toggle_steps=int(rng.integers(*toggle_steps)))))
    return plan


def release_probe_draws(paths: list[Path], modes: np.ndarray, config: ProbeConfig, toggle_steps: tuple[int, int],
                        uniform: Callable[[int, np.random.Generator], list],
                        travel_steps: int = GRIPPER_TRAVEL_STEPS) -> Callable:
    """An arm domain's probes (:meth:`modeground.domain.Domain.probes`): a function
    ``(count, rng) -> draws`` of :func:`plan_release_probes` (arguments as there), or
    ``uniform(count, rng)`` replays where no mode change falls in a hold."""

    def draw(count, rng):
        plan = plan_release_probes(paths, modes, config, toggle_steps, seed=rng, count=count,
                                   travel_steps=travel_steps)
        return plan if plan or not count else uniform(count, rng)
    return draw


def plan_push_releases(paths: list[Path], config: ProbeConfig, replay_config: ReplayConfig,
                       seed) -> list[tuple[int, Perturbation]]:
    """(demo index, perturbation) pairs: ``config.push_releases`` ``push+release`` per
    demonstration that holds the object, begun uniformly in the last ``config.push_window``
    steps of its :func:`held_span`; pushes and toggles drawn as ``replay_config`` says."""
    rng = np.random.default_rng(seed)
    plan = []
    for demo, path in enumerate(paths):
        first, last = held_span(path)
        if last < first:
            continue
        for _ in range(config.push_releases):
            start = int(rng.integers(max(first, last - config.push_window), last + 1))
            plan.append((demo, draw_push_release(path, start, replay_config, rng)))
    return plan
