"""One simulated Meta-World episode, its recording, and the HDF5 file episodes are kept in."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from modeground.domains.metaworld.modes import modes_from_events
from modeground.errors import InputError
from modeground.io import atomic_path


@dataclass
class Episode:
    """T steps; row t is the situation *before* action t (robomimic's convention).

    ``features: (T, D) float32``; ``actions: (T, 4) float32`` (hand motion in [-1, 1], then
    the gripper command); ``events: (T, K-1) bool``, the ground truth's events
    (:mod:`.modes`, evaluation only); ``placement: (R,) float64``, the reset that starts
    it; ``success``: Meta-World's ``info["success"]`` after the last action; ``attrs``: how
    it was made (the perturbation, the demonstration's attempt)."""

    features: np.ndarray
    actions: np.ndarray
    events: np.ndarray
    placement: np.ndarray
    success: bool
    attrs: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.actions)

    def true_modes(self) -> np.ndarray:
        return modes_from_events(self.events)


class EpisodeRecorder:
    """Collects an episode's rows while a controller drives ``sim``."""

    def __init__(self, sim, placement: np.ndarray):
        self.sim, self.placement = sim, placement
        self.rows: dict[str, list] = {"features": [], "actions": [], "events": []}

    def __len__(self) -> int:
        return len(self.rows["actions"])

    def step(self, action: np.ndarray) -> None:
        self.rows["features"].append(self.sim.features())
        self.rows["events"].append(self.sim.events())
        self.rows["actions"].append(np.asarray(action, dtype=np.float32))
        self.sim.step(action)

    def finish(self, **attrs) -> Episode:
        r = self.rows
        return Episode(np.array(r["features"], dtype=np.float32), np.array(r["actions"], dtype=np.float32),
                       np.array(r["events"], dtype=bool), self.placement, self.sim.success, attrs)


def save_episodes(path: str | Path, task_name: str, episodes: list[Episode]) -> None:
    """``data/demo_<i>`` groups (``features``, ``actions``, ``events``, ``placement``; attrs
    ``success`` and ``info``, JSON), the task in the file's ``task`` attribute; written atomically."""
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        f.attrs["task"] = task_name
        data = f.create_group("data")
        for i, episode in enumerate(episodes):
            group = data.create_group(f"demo_{i}")
            for name in ("features", "actions", "events", "placement"):
                group.create_dataset(name, data=getattr(episode, name), compression="gzip")
            group.attrs["success"] = bool(episode.success)
            group.attrs["info"] = json.dumps(episode.attrs)


def load_episodes(path: str | Path, task_name: str, width: int) -> list[Episode]:
    """What :func:`save_episodes` wrote, checked against the task and its ``width`` features."""
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("task") != task_name:
                raise InputError(f"the file is of the task {f.attrs.get('task')!r}; expected {task_name!r}", str(path))
            groups = sorted(f["data"], key=lambda name: int(name.split("_")[-1]))
            episodes = [_read_episode(f["data"][name]) for name in groups]
    except (OSError, KeyError) as err:
        raise InputError(f"not a modeground Meta-World episode file ({err})", str(path)) from None
    for name, episode in zip(groups, episodes):
        if episode.features.shape[1:] != (width,):
            raise InputError(f"data/{name}/features has shape {episode.features.shape}; expected (T, {width})",
                             str(path))
    return episodes


def _read_episode(group) -> Episode:
    return Episode(group["features"][()], group["actions"][()], group["events"][()], group["placement"][()],
                   bool(group.attrs["success"]), json.loads(group.attrs["info"]))
