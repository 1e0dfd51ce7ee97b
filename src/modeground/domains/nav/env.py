"""A Gymnasium environment for the 2D polygon navigation task."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from modeground.domains.nav.task import PolygonTask
from modeground.domains.nav.batch import MAX_STEP, START_MARGIN, EpisodeDraws, NavBatch, PerturbationConfig


class PolygonNavEnv(gym.Env):
    """Observation ``(x, y)``; action ``(dx, dy)`` clipped to norm 0.1.

    Terminated on an invalid mode transition (reward 0) or on reaching the goal polygon
    (reward 1); truncated after ``max_steps``.  ``info["mode"]`` is the true mode.
    ``reset(options={"draws": one_episode, "perturb": True})`` plays an episode of
    :class:`~modeground.domains.nav.batch.EpisodeDraws` (its start and its external
    perturbations, ``info["teleported"]``); every step is a one-episode
    :class:`~modeground.domains.nav.batch.NavBatch` step, so it plays out exactly as in
    the batched rollout.
    """

    metadata = {"render_modes": []}

    def __init__(self, task: PolygonTask, max_steps: int = 500,
                 perturbation: PerturbationConfig = PerturbationConfig()):
        self.task = task
        self.max_steps = max_steps
        self.perturbation = perturbation
        low, high = task.bounds[:, 0].astype(np.float32), task.bounds[:, 1].astype(np.float32)
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.action_space = gym.spaces.Box(-MAX_STEP, MAX_STEP, shape=(2,), dtype=np.float32)
        self._episode: NavBatch | None = None  # the batched env with one episode: one set of rules

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        draws: EpisodeDraws | None = options.get("draws")
        if draws is None:
            start = options.get("start")
            if start is None:
                start = self.task.sample_free(self.np_random, 1, margin=START_MARGIN)[0]
            count = self.perturbation.max_count
            draws = EpisodeDraws(np.asarray(start, dtype=np.float32)[None], np.ones((1, count), dtype=np.int64),
                                 np.zeros((1, count, 2), dtype=np.float32))
        self._episode = NavBatch(self.task, draws, bool(options.get("perturb")), self.max_steps, self.perturbation)
        return self._episode.states[0].copy(), {"mode": int(self._episode.modes[0])}

    def step(self, action):
        episode = self._episode
        teleports = len(episode.teleports)
        state = episode.step(np.zeros(1, dtype=np.int64), np.asarray(action, dtype=np.float32)[None])[0]
        status = episode.status[0]
        reached = status == NavBatch.SUCCESS
        info = {"mode": int(episode.modes[0]), "invalid_transition": bool(status == NavBatch.INVALID),
                "success": bool(reached), "teleported": len(episode.teleports) > teleports}
        terminated = bool(status in (NavBatch.SUCCESS, NavBatch.INVALID))
        return state.copy(), float(reached), terminated, bool(status == NavBatch.TIMEOUT), info
