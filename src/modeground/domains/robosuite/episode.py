"""One simulated trajectory as the labelling and the HDF5 files need it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from modeground.domains.robosuite.modes import ground_truth_modes
from modeground.domains.robosuite.sim import ManipulationSim


@dataclass
class Episode:
    """T steps; row t is the situation *before* action t (robomimic's convention).

    ``features: (T, D) float32``, ``actions: (T, 7)``, ``states: (T, S)`` flattened MuJoCo
    states, ``contact: (T,) bool`` gripper-object contact, ``object_pos: (T, 3)``,
    ``success``: the simulator's check after the last action, ``attrs``: how it was made
    (perturbation kind and times), kept in the file beside it."""

    features: np.ndarray
    actions: np.ndarray
    states: np.ndarray
    contact: np.ndarray
    object_pos: np.ndarray
    success: bool
    attrs: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.actions)

    def true_modes(self, task, scene) -> np.ndarray:
        return ground_truth_modes(task, scene, self.contact, self.object_pos)


class EpisodeRecorder:
    """Collects the rows of an episode while a controller drives ``sim``."""

    def __init__(self, sim: ManipulationSim):
        self.sim = sim
        self.rows: dict[str, list] = {"features": [], "actions": [], "states": [], "contact": [], "object_pos": []}

    def step(self, action: np.ndarray) -> None:
        signals = self.sim.signals()
        self.rows["features"].append(signals.features)
        self.rows["states"].append(self.sim.state())
        self.rows["contact"].append(signals.contact)
        self.rows["object_pos"].append(signals.object_pos)
        self.rows["actions"].append(np.asarray(action, dtype=np.float32))
        self.sim.step(action)

    def finish(self, **attrs) -> Episode:
        r = self.rows
        return Episode(np.array(r["features"], dtype=np.float32), np.array(r["actions"], dtype=np.float32),
                       np.array(r["states"]), np.array(r["contact"], dtype=bool),
                       np.array(r["object_pos"], dtype=np.float32), self.sim.success(), attrs)
