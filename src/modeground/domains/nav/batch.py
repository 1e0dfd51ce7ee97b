"""Batched 2D navigation episodes with the paper's external perturbations.

Every episode draws its randomness from its own stream, ``default_rng([seed, episode])``:
the start point, and for the perturbations the number of eligible steps before each
teleport (geometric with ``probability``) and the free-space points it lands on. So one
episode plays out the same alone (:class:`~modeground.domains.nav.env.PolygonNavEnv`) as
inside a batch of a thousand (:class:`NavBatch`), and all methods face the same episodes.

The perturbation rule (the authors' environment): with ``probability`` per step, once the
agent has left the start mode and at least ``min_gap`` steps after the previous teleport,
the agent is moved to a uniformly random free-space point; at most ``max_count`` times.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from modeground.policies.space import StepSpace
from modeground.domains.nav.task import FreeSpaceSampler, PolygonTask, allowed_transitions

MAX_STEP = 0.1
START_MARGIN = 0.1


@dataclass(frozen=True)
class PerturbationConfig:
    probability: float = 0.03
    min_gap: int = 100
    max_count: int = 3


@dataclass
class EpisodeDraws:
    """``starts: (E, 2)``; ``waits: (E, C)`` eligible steps before each teleport;
    ``targets: (E, C, 2)`` where each teleport lands."""

    starts: np.ndarray
    waits: np.ndarray
    targets: np.ndarray

    @classmethod
    def draw(cls, task: PolygonTask, episodes: int, seed: int,
             perturbation: PerturbationConfig = PerturbationConfig()) -> EpisodeDraws:
        sampler = FreeSpaceSampler(task, START_MARGIN)
        starts, waits, targets = [], [], []
        for episode in range(episodes):
            rng = np.random.default_rng([seed, episode])
            starts.append(sampler.sample(rng, 1)[0])
            waits.append(rng.geometric(perturbation.probability, size=perturbation.max_count))
            targets.append(sampler.sample(rng, perturbation.max_count))
        return cls(np.array(starts, dtype=np.float32), np.array(waits), np.array(targets, dtype=np.float32))

    def __getitem__(self, index) -> EpisodeDraws:
        return EpisodeDraws(self.starts[index], self.waits[index], self.targets[index])

    def __len__(self) -> int:
        return len(self.starts)


class Perturber:
    """Decides, step by step, which episodes are teleported (``perturb=False``: none)."""

    def __init__(self, draws: EpisodeDraws, config: PerturbationConfig, perturb: bool):
        n = len(draws)
        self.draws, self.config, self.perturb = draws, config, perturb
        self.count = np.zeros(n, dtype=np.int64)
        self.left_start = np.zeros(n, dtype=bool)
        self.since_last = np.full(n, config.min_gap, dtype=np.int64)  # steps since the previous teleport
        self.eligible_steps = np.zeros(n, dtype=np.int64)

    def step(self, index: np.ndarray, modes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """After a move of episodes ``index`` into ``modes``: which of them are teleported
        (a bool mask) and where to (``(M, 2)`` for the teleported ones)."""
        self.left_start[index] |= modes != 0
        self.since_last[index] += 1
        if not self.perturb:
            return np.zeros(len(index), dtype=bool), np.empty((0, 2), dtype=np.float32)
        count = self.count[index]
        eligible = self.left_start[index] & (self.since_last[index] >= self.config.min_gap) & \
            (count < self.config.max_count)
        self.eligible_steps[index] += eligible
        wait = self.draws.waits[index, np.minimum(count, self.config.max_count - 1)]
        fire = eligible & (self.eligible_steps[index] >= wait)
        fired = index[fire]
        targets = self.draws.targets[fired, self.count[fired]]
        self.count[fired] += 1
        self.since_last[fired] = 0
        self.eligible_steps[fired] = 0
        return fire, targets


def step_space(task: PolygonTask) -> StepSpace:
    """The policies' view of the task: states in its bounds, steps of at most :data:`MAX_STEP`."""
    return StepSpace(task.bounds, MAX_STEP)


class NavBatch:
    """E episodes at once. ``step(index, actions)`` moves the running episodes ``index``;
    an episode ends on an invalid true transition (failure), in the goal (success) or at
    ``max_steps``. Teleports (polygon -> free space) are valid transitions."""

    RUNNING, SUCCESS, INVALID, TIMEOUT = 0, 1, 2, 3

    def __init__(self, task: PolygonTask, draws: EpisodeDraws, perturb: bool, max_steps: int,
                 perturbation: PerturbationConfig = PerturbationConfig()):
        self.task, self.max_steps, self.space = task, max_steps, step_space(task)
        self.allowed = allowed_transitions(task.num_modes)
        self.perturber = Perturber(draws, perturbation, perturb)
        self.states = draws.starts.astype(np.float32).copy()
        self.modes = task.true_modes(self.states)
        self.status = np.zeros(len(draws), dtype=np.int64)
        self.steps = np.zeros(len(draws), dtype=np.int64)
        self.failure: dict[int, tuple[int, int, int, np.ndarray]] = {}  # episode -> (step, from, to, where)
        self.teleports: list[tuple[int, int]] = []  # (episode, step)

    @property
    def running(self) -> np.ndarray:
        return np.flatnonzero(self.status == self.RUNNING)

    def step(self, index: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Moves episodes ``index`` by ``actions: (M, 2)``; returns their new states ``(M, 2)``."""
        low, high = self.task.bounds[:, 0], self.task.bounds[:, 1]
        new = np.clip(self.states[index] + self.space.clip(actions), low, high).astype(np.float32)
        modes = self.task.true_modes(new)
        old = self.modes[index]
        self.steps[index] += 1
        invalid = ~self.allowed[old, modes]
        for i in np.flatnonzero(invalid):
            self.failure[int(index[i])] = (int(self.steps[index[i]]), int(old[i]), int(modes[i]), new[i].copy())
        self.status[index[invalid]] = self.INVALID
        self.status[index[~invalid & (modes == self.task.goal_mode)]] = self.SUCCESS
        alive = self.status[index] == self.RUNNING
        fire, targets = self.perturber.step(index[alive], modes[alive])
        moved = np.flatnonzero(alive)[fire]
        new[moved], modes[moved] = targets, 0
        self.teleports += [(int(e), int(self.steps[e])) for e in index[moved]]
        self.states[index], self.modes[index] = new, modes
        timeout = (self.status[index] == self.RUNNING) & (self.steps[index] >= self.max_steps)
        self.status[index[timeout]] = self.TIMEOUT
        return new
