"""What happens to a policy's actions while it runs: the perturbations of the paper's
Table 3 and the task-level drop of its scooping experiment.

- **Pushes** (the authors' evaluation code): at each step a ``push_chance`` chance to
  start a push of ``push_steps`` steps that adds ``push_strength`` (normalised action
  units) to the position command, toward a random direction in [-1, 1]^3 with z >= 0.5
  (up and away, never into the table); at most ``max_pushes`` per episode, one at a time.
- **Gripper openings**: at each step an ``open_chance`` chance that the gripper is
  forced open for 5-20 steps; at most one per episode.
- **Drop** (the ``drop`` setting): once the object is held and lifted the task's
  ``drop_lift`` above where it rested (:class:`~.tasks.ManipulationTask`), the hand is
  held still and the gripper forced open until the object is out of the hand and falling
  has stopped (at most ``drop_steps`` steps); once per episode.

Each episode's schedule is drawn up front from its own stream (:func:`draw_episode`), so
every method meets the same episodes and an episode plays the same in any worker.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

SETTINGS = ("clean", "perturbed", "drop")


@dataclass(frozen=True)
class DisturbanceConfig:
    push_chance: float = 0.1
    push_steps: int = 10
    push_strength: float = 1.0
    max_pushes: int = 2
    open_chance: float = 0.01
    open_steps: tuple[int, int] = (5, 20)
    max_openings: int = 1
    drop_steps: int = 40


@dataclass(frozen=True)
class EpisodeDraw:
    """One episode's randomness: ``placement``, the seed of the objects' placement;
    ``pushes``: ``(start step, direction (3,))``; ``openings``: ``(start step, steps)``."""

    index: int
    placement: int
    pushes: tuple[tuple[int, tuple[float, float, float]], ...]
    openings: tuple[tuple[int, int], ...]

    def push(self, step: int, config: DisturbanceConfig) -> np.ndarray:
        """``(3,)`` what the pushes add to the position command at ``step``."""
        out = np.zeros(3)
        for start, direction in self.pushes:
            if start <= step < start + config.push_steps:
                out += config.push_strength * np.asarray(direction)
        return out

    def forced_open(self, step: int) -> bool:
        return any(start <= step < start + steps for start, steps in self.openings)


def _schedule(chances: np.ndarray, lengths: list[int], most: int) -> list[tuple[int, int]]:
    """``(start, length)`` of events that begin where ``chances[t]`` hit, one at a time, at most ``most``."""
    out, busy_until = [], 0
    for step in np.flatnonzero(chances):
        if len(out) == most:
            break
        if step >= busy_until:
            out.append((int(step), lengths[len(out)]))
            busy_until = step + lengths[len(out) - 1]
    return out


def draw_episode(seed: int, index: int, horizon: int, config: DisturbanceConfig = DisturbanceConfig()) -> EpisodeDraw:
    """Episode ``index`` of the policy evaluation of ``seed``: the same for every method and setting."""
    rng = np.random.default_rng([seed, zlib.crc32(b"policy_episodes"), index])
    placement = int(rng.integers(2**31))
    push_hits = rng.random(horizon) < config.push_chance
    directions = rng.uniform(-1.0, 1.0, (config.max_pushes, 3))
    directions[:, 2] = rng.uniform(0.5, 1.0, config.max_pushes)
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    open_hits = rng.random(horizon) < config.open_chance
    open_lengths = rng.integers(config.open_steps[0], config.open_steps[1] + 1, config.max_openings).tolist()
    pushes = _schedule(push_hits, [config.push_steps] * config.max_pushes, config.max_pushes)
    return EpisodeDraw(index, placement,
                       tuple((start, tuple(float(v) for v in directions[n])) for n, (start, _) in enumerate(pushes)),
                       tuple(_schedule(open_hits, open_lengths, config.max_openings)))


def draw_episodes(seed: int, count: int, horizon: int,
                  config: DisturbanceConfig = DisturbanceConfig()) -> list[EpisodeDraw]:
    return [draw_episode(seed, index, horizon, config) for index in range(count)]
