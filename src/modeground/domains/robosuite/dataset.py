"""Between simulated episodes, robomimic-layout files and the TrajectorySet training reads."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from modeground.data import TrajectorySet
from modeground.domains.robosuite.episode import Episode
from modeground.domains.robosuite.features import sign_quaternions
from modeground.domains.robosuite.tasks import ManipulationTask
from modeground.errors import InputError
from modeground.manipulation.grounding import trajectory_set
from modeground.domains.robosuite.robomimic import Trajectory, read_trajectories


def episode_to_trajectory(task: ManipulationTask, episode: Episode, model_file: str = "") -> Trajectory:
    columns = np.cumsum([0] + [width for _, width in task.features])
    obs = {name: episode.features[:, columns[i]:columns[i + 1]] for i, (name, _) in enumerate(task.features)}
    return Trajectory(obs, episode.actions, episode.states, episode.success, episode.contact, model_file,
                      dict(episode.attrs))


def trajectory_to_episode(task: ManipulationTask, traj: Trajectory, sim=None, where: str = "") -> Episode:
    """Features from ``obs`` when it holds all of the task's (our files), else recomputed
    from ``states`` in ``sim`` (robomimic's own files, whose obs use other names and frames),
    after loading the trajectory's ``model_file`` into it where it has one.
    Quaternions from ``obs`` are re-signed as this version signs them (earlier versions
    put objects' on ``w >= 0``; ``features.py``)."""
    if all(name in traj.obs for name, _ in task.features) and traj.contact is not None:
        obs = sign_quaternions(task, {name: traj.obs[name].reshape(len(traj), -1) for name, _ in task.features})
        features = np.concatenate([obs[name] for name, _ in task.features], axis=1)
        object_pos = traj.obs[f"{task.object}_pos"]
        contact = traj.contact
    else:
        if sim is None:
            raise InputError("the file's obs lack this task's features, and recomputing them from 'states' "
                             "needs the simulator (install the [robosuite] extra)", where)
        if traj.model_file:
            sim.load_model(traj.model_file, where)
        features, contact, object_pos = replay_states(sim, traj.states, where)
    success = traj.success if traj.success is not None else True
    return Episode(np.asarray(features, dtype=np.float32), traj.actions, traj.states, np.asarray(contact, bool),
                   np.asarray(object_pos, dtype=np.float32), success, dict(traj.info))


def replay_states(sim, states: np.ndarray, where: str = "") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``states: (T, S)`` -> features ``(T, D)``, contact ``(T,)``, object_pos ``(T, 3)``."""
    expected = len(sim.state())
    if states.shape[1] != expected:
        raise InputError(f"'states' rows have {states.shape[1]} entries; this robosuite model's state has "
                         f"{expected} (a file from another robosuite version or robot?)", where)
    rows = []
    for state in states:
        sim.reset_to(state)
        rows.append(sim.signals())
    return (np.array([r.features for r in rows]), np.array([r.contact for r in rows]),
            np.array([r.object_pos for r in rows]))


def load_episodes(task: ManipulationTask, path: str | Path, sim=None) -> list[Episode]:
    trajectories, env_args = read_trajectories(path)
    name = env_args.get("env_name")
    if name and name != task.env_name:
        raise InputError(f"env_args names the environment {name!r}; the task {task.name!r} is {task.env_name!r}",
                         str(path))
    return [trajectory_to_episode(task, t, sim, f"{path}: data/demo_{i}") for i, t in enumerate(trajectories)]


def true_modes(task: ManipulationTask, scene, episodes: list[Episode]) -> np.ndarray:
    """The appendix's modes of each episode, ``(N, T) int64``, laid out as
    :func:`to_trajectory_set` lays out the episodes: -1 past each one's end."""
    modes = np.full((len(episodes), max(len(e) for e in episodes)), -1, dtype=np.int64)
    for i, episode in enumerate(episodes):
        modes[i, :len(episode)] = episode.true_modes(task, scene)
    return modes


def to_trajectory_set(task: ManipulationTask, episodes: list[Episode]) -> TrajectorySet:
    """:func:`modeground.manipulation.grounding.trajectory_set` in ``task``'s feature layout."""
    return trajectory_set(task.feature_names, episodes)
