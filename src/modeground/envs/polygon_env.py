"""A Gymnasium environment for the 2D polygon navigation task."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from modeground.envs.polygon import PolygonTask, allowed_transitions

MAX_STEP = 0.1


class PolygonNavEnv(gym.Env):
    """Observation ``(x, y)``; action ``(dx, dy)`` clipped to norm 0.1.

    Terminated on an invalid mode transition (reward 0) or on reaching the goal polygon
    (reward 1); truncated after ``max_steps``.  ``info["mode"]`` is the true mode.
    """

    metadata = {"render_modes": []}

    def __init__(self, task: PolygonTask, max_steps: int = 500):
        self.task = task
        self.max_steps = max_steps
        self._allowed = allowed_transitions(task.num_modes)
        low, high = task.bounds[:, 0].astype(np.float32), task.bounds[:, 1].astype(np.float32)
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.action_space = gym.spaces.Box(-MAX_STEP, MAX_STEP, shape=(2,), dtype=np.float32)
        self._position = np.zeros(2, dtype=np.float32)
        self._mode = 0
        self._steps = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        start = (options or {}).get("start")
        if start is None:
            start = self.task.sample_free(self.np_random, 1, margin=0.1)[0]
        self._position = np.asarray(start, dtype=np.float32)
        self._mode = int(self.task.true_modes(self._position))
        self._steps = 0
        return self._position.copy(), {"mode": self._mode}

    def step(self, action):
        action = np.asarray(action, dtype=np.float32)
        norm = float(np.linalg.norm(action))
        if norm > MAX_STEP:
            action = action * (MAX_STEP / norm)
        low, high = self.observation_space.low, self.observation_space.high
        self._position = np.clip(self._position + action, low, high).astype(np.float32)
        mode = int(self.task.true_modes(self._position))
        valid = bool(self._allowed[self._mode, mode])
        self._mode = mode
        self._steps += 1
        reached = valid and mode == self.task.goal_mode
        terminated = reached or not valid
        truncated = not terminated and self._steps >= self.max_steps
        info = {"mode": mode, "invalid_transition": not valid, "success": reached}
        return self._position.copy(), float(reached), terminated, truncated, info
