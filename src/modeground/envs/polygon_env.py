"""A Gymnasium environment for the 2D polygon navigation task."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from modeground.envs.polygon import PolygonTask, allowed_transitions
from modeground.envs.polygon_rollout import MAX_STEP, START_MARGIN, EpisodeDraws, PerturbationConfig, Perturber, clip_actions


class PolygonNavEnv(gym.Env):
    """Observation ``(x, y)``; action ``(dx, dy)`` clipped to norm 0.1.

    Terminated on an invalid mode transition (reward 0) or on reaching the goal polygon
    (reward 1); truncated after ``max_steps``.  ``info["mode"]`` is the true mode.
    ``reset(options={"draws": one_episode, "perturb": True})`` plays an episode of
    :class:`~modeground.envs.polygon_rollout.EpisodeDraws` (its start and its external
    perturbations, ``info["teleported"]``) exactly as the batched rollout does.
    """

    metadata = {"render_modes": []}

    def __init__(self, task: PolygonTask, max_steps: int = 500,
                 perturbation: PerturbationConfig = PerturbationConfig()):
        self.task = task
        self.max_steps = max_steps
        self.perturbation = perturbation
        self._perturber: Perturber | None = None
        self._allowed = allowed_transitions(task.num_modes)
        low, high = task.bounds[:, 0].astype(np.float32), task.bounds[:, 1].astype(np.float32)
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.action_space = gym.spaces.Box(-MAX_STEP, MAX_STEP, shape=(2,), dtype=np.float32)
        self._position = np.zeros(2, dtype=np.float32)
        self._mode = 0
        self._steps = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        draws: EpisodeDraws | None = options.get("draws")
        start = draws.starts[0] if draws is not None else options.get("start")
        if start is None:
            start = self.task.sample_free(self.np_random, 1, margin=START_MARGIN)[0]
        self._perturber = None if draws is None else Perturber(draws, self.perturbation, bool(options.get("perturb")))
        self._position = np.asarray(start, dtype=np.float32)
        self._mode = int(self.task.true_modes(self._position))
        self._steps = 0
        return self._position.copy(), {"mode": self._mode}

    def step(self, action):
        action = clip_actions(np.asarray(action, dtype=np.float32))
        low, high = self.task.bounds[:, 0], self.task.bounds[:, 1]
        self._position = np.clip(self._position + action, low, high).astype(np.float32)
        mode = int(self.task.true_modes(self._position))
        valid = bool(self._allowed[self._mode, mode])
        self._mode = mode
        self._steps += 1
        reached = valid and mode == self.task.goal_mode
        terminated = reached or not valid
        teleported = False
        if not terminated and self._perturber is not None:
            fire, target = self._perturber.step(np.zeros(1, dtype=np.int64), np.array([mode]))
            if fire[0]:
                self._position, self._mode, teleported = target[0].astype(np.float32), 0, True
        truncated = not terminated and self._steps >= self.max_steps
        info = {"mode": self._mode, "invalid_transition": not valid, "success": reached, "teleported": teleported}
        return self._position.copy(), float(reached), terminated, truncated, info
