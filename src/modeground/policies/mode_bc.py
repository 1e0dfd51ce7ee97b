"""GLiDE+BC: demonstrations segmented by the classifier, one BC policy per mode, and a
pseudo-attractor per mode that pulls out-of-distribution states back toward the demos.

The pseudo-attractor of mode k is the mean state at which demonstrations enter mode k+1
from mode k (for the goal mode: the mean final state). Far from the demonstrations of
the current mode (farther than ``threshold``), the action is a weighted sum of the mode's
BC action and a full step toward the attractor (paper, "Mode-Based Motion Generation").

Two run-time uses of the classifier beyond the paper's, on by default (``ModeBCConfig``):
the current mode is the classifier's prediction filtered by the plan
(:func:`~modeground.policies.monitor.track_modes`), and an action whose landing state the
classifier puts in a mode the plan does not allow next is turned until it does not
(:func:`~modeground.policies.guard.guard_steps`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from modeground.policies.bc import BCConfig, demo_pairs, fit_mode_regressors, mode_datasets
from modeground.policies.clearance import ClearanceMaps
from modeground.policies.guard import forward_steps, guard_steps
from modeground.policies.monitor import track_modes
from modeground.policies.space import StepSpace


def pseudo_attractors(demos: np.ndarray, modes: np.ndarray, num_modes: int) -> np.ndarray:
    """``demos: (M, T, D)``, ``modes: (M, T)`` predicted -> ``(K, D)``: for k < K-1 the mean
    first state in mode k+1 after mode k; for the goal mode the mean final state. A
    transition no demo makes falls back to the mean of the later mode's states."""
    out = np.zeros((num_modes, demos.shape[-1]), dtype=np.float64)
    entered = (modes[:, :-1, None] == np.arange(num_modes - 1)) & (modes[:, 1:, None] == np.arange(1, num_modes))
    for k in range(num_modes - 1):
        demo, step = np.nonzero(entered[..., k])
        if len(demo):
            first = {d: s for d, s in zip(demo[::-1], step[::-1])}  # earliest entry per demo
            out[k] = np.mean([demos[d, s + 1] for d, s in first.items()], axis=0)
        else:
            later = demos[modes == k + 1]
            out[k] = later.mean(0) if len(later) else demos[modes == k].mean(0)
    out[-1] = demos[:, -1].mean(0)
    return out


def unit_toward(states: np.ndarray, targets: np.ndarray) -> np.ndarray:
    delta = targets - states
    return delta / np.maximum(np.linalg.norm(delta, axis=-1, keepdims=True), 1e-9)


@dataclass(frozen=True)
class ModeBCConfig:
    threshold: float = 1.0  # distance from the mode's demo states beyond which the attractor acts
    weight: float = 0.8  # the attractor's share of the action there
    track: bool = True  # the mode follows the plan, not every prediction
    guard: bool = True  # actions are turned away from modes the plan does not allow next
    keep: float = 0.6  # distance the guard keeps from modes the plan does not allow next


class ModeBCPolicy:
    """One BC regressor per (training seed, mode); the classifier picks the mode every step."""

    name = "glide_bc"

    def __init__(self, classifier, feasibility: np.ndarray, demos: np.ndarray, space: StepSpace, seeds: list[int],
                 config: BCConfig = BCConfig(), mode_config: ModeBCConfig = ModeBCConfig()):
        self.classifier, self.config, self.feasibility, self.space = classifier, mode_config, feasibility, space
        self.allowed = forward_steps(feasibility)
        self.clearance = ClearanceMaps(classifier, space.bounds, self.allowed) if mode_config.guard else None
        self.num_modes = classifier.config.num_modes
        demo_modes = classifier.predict(demos)
        x, y = demo_pairs(demos)
        step_modes = demo_modes[:, :-1].reshape(-1)
        per_mode = mode_datasets(x, y, step_modes[:, None] == np.arange(self.num_modes))
        self.model = fit_mode_regressors(per_mode, seeds, config)
        self.attractors = pseudo_attractors(demos, demo_modes, self.num_modes)
        self.trees = [cKDTree(xs) for xs, _ in per_mode]

    def reset(self, members: np.ndarray, states: np.ndarray) -> None:
        self.members = members
        self.modes = np.zeros(len(states), dtype=np.int64)  # every episode starts in the plan's first mode
        self.expected = states.copy()
        self.turns = np.zeros(len(states))  # the guard's last turn per episode

    def act(self, index: np.ndarray, states: np.ndarray) -> np.ndarray:
        predicted = self.classifier.predict(states)
        if self.config.track:
            pushed = np.linalg.norm(states - self.expected[index], axis=-1) > 2 * self.space.max_step
            modes = track_modes(self.modes[index], predicted, pushed, self.feasibility)
        else:
            modes = predicted
        self.modes[index] = modes
        actions = self.space.clip(self.model.predict(states, self.members[index] * self.num_modes + modes))
        distance = np.zeros(len(states))
        for k in np.unique(modes):
            rows = modes == k
            distance[rows] = self.trees[k].query(states[rows])[0]
        far = distance > self.config.threshold
        pull = self.space.max_step * unit_toward(states[far], self.attractors[modes[far]])
        actions[far] = (1 - self.config.weight) * actions[far] + self.config.weight * pull
        if self.config.guard:
            actions, self.turns[index] = guard_steps(self.classifier, states, actions, modes, predicted, self.allowed,
                                                     self.turns[index], self.clearance, self.config.keep)
        self.expected[index] = states + actions
        return actions
