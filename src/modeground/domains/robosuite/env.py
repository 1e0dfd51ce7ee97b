"""A Gymnasium environment over :class:`ManipulationSim`, for policies on Lift, Can, Square."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from modeground.domains.robosuite.sim import ManipulationSim
from modeground.domains.robosuite.tasks import ManipulationTask


class ManipulationEnv(gym.Env):
    """Observation: the task's named features ``(D,)`` (``task.feature_names`` order);
    action: the OSC pose delta and gripper command ``(7,)`` in [-1, 1].

    Terminated with reward 1 when the simulator's success check holds; truncated after
    ``max_steps``. ``reset(seed=S)`` gives the same object placement as
    ``ManipulationSim.reset(S)`` (so as the scripted demonstration of seed S);
    ``info`` has ``contact`` (gripper-object) and ``success``.
    """

    metadata = {"render_modes": []}

    def __init__(self, task: ManipulationTask, max_steps: int = 500):
        self.task = task
        self.max_steps = max_steps
        self.sim = ManipulationSim(task)
        dim = len(task.feature_names)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(dim,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(7,), dtype=np.float32)
        self._steps = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.sim.reset(int(self.np_random.integers(2**31)) if seed is None else seed)
        self._steps = 0
        return self.sim.features(), {"contact": self.sim.contact(), "success": False}

    def step(self, action):
        self.sim.step(np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0))
        self._steps += 1
        signals = self.sim.signals()
        info = {"contact": signals.contact, "success": signals.success}
        return signals.features, float(signals.success), signals.success, self._steps >= self.max_steps, info
