"""robomimic's HDF5 layout for manipulation trajectories (needs h5py, the ``[robosuite]`` extra).

A file holds ``data/demo_N`` groups, each with ``obs/<key> (T, ...)``, ``actions (T, A)``,
``states (T, S)`` (flattened MuJoCo states), ``rewards (T,)``, ``dones (T,)`` and the attrs
``num_samples`` and ``model_file``; ``data`` carries ``total`` and ``env_args`` (JSON).
modeground adds, without breaking robomimic readers: a ``success`` attr per trajectory,
the JSON attr ``modeground`` (how the trajectory was made), and a ``contact (T,)``
dataset (gripper-object contact, for the ground-truth modes).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from modeground.errors import InputError
from modeground.io import atomic_path


def _h5py():
    try:
        import h5py
    except ImportError:
        raise InputError("h5py is not installed; install the extra: pip install 'modeground[robosuite]'") from None
    return h5py


@dataclass
class Trajectory:
    """One ``data/demo_N`` group. ``obs: key -> (T, ...)``; ``success`` is None when the
    file does not say (robomimic's own datasets hold successful demonstrations only)."""

    obs: dict[str, np.ndarray]
    actions: np.ndarray
    states: np.ndarray
    success: bool | None = None
    contact: np.ndarray | None = None
    model_file: str = ""
    info: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.actions)


def write_trajectories(path: str | Path, trajectories: list[Trajectory], env_args: dict) -> None:
    """Writes a complete file atomically (a crash leaves the old file or none)."""
    h5py = _h5py()
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w", track_order=True) as f:
            data = f.create_group("data")
            total = 0
            for i, traj in enumerate(trajectories):
                _write_group(data.create_group(f"demo_{i}"), traj)
                total += len(traj)
            data.attrs["total"] = total
            data.attrs["env_args"] = json.dumps(env_args)


def _write_group(group, traj: Trajectory) -> None:
    n = len(traj)
    obs = group.create_group("obs")
    for key, value in traj.obs.items():
        obs.create_dataset(key, data=value)
    group.create_dataset("actions", data=traj.actions)
    group.create_dataset("states", data=traj.states)
    rewards = np.zeros(n, dtype=np.float64)
    dones = np.zeros(n, dtype=np.int64)
    dones[-1] = 1
    if traj.success:
        rewards[-1] = 1.0
    group.create_dataset("rewards", data=rewards)
    group.create_dataset("dones", data=dones)
    if traj.contact is not None:
        group.create_dataset("contact", data=np.asarray(traj.contact, dtype=bool))
    group.attrs["num_samples"] = n
    group.attrs["model_file"] = traj.model_file
    if traj.success is not None:
        group.attrs["success"] = bool(traj.success)
    if traj.info:
        group.attrs["modeground"] = json.dumps(traj.info)


def _demo_order(names) -> list[str]:
    """robomimic's demo_0, demo_1, ..., demo_10 order (numeric, not lexical)."""
    def key(name: str):
        tail = name.rsplit("_", 1)[-1]
        return (0, int(tail), name) if tail.isdigit() else (1, 0, name)
    return sorted(names, key=key)


def read_trajectories(path: str | Path) -> tuple[list[Trajectory], dict]:
    """``(trajectories, env_args)`` of a robomimic-layout file, ours or robomimic's own."""
    h5py = _h5py()
    path = Path(path)
    src = str(path)
    if not path.is_file():
        raise InputError("file not found", src)
    try:
        f = h5py.File(path, "r")
    except OSError:
        raise InputError("not a readable HDF5 file", src) from None
    with f:
        if "data" not in f:
            raise InputError("no 'data' group; expected robomimic's layout data/demo_N/{obs,actions,states}", src)
        data = f["data"]
        env_args = json.loads(data.attrs.get("env_args", "{}"))
        out = [_read_group(data[name], f"{src}: data/{name}") for name in _demo_order(data.keys())]
    if not out:
        raise InputError("the 'data' group holds no trajectories", src)
    return out, env_args


def _read_group(group, where: str) -> Trajectory:
    for key in ("actions", "states"):
        if key not in group:
            raise InputError(f"missing dataset {key!r}", where)
    actions, states = group["actions"][()], group["states"][()]
    if len(states) != len(actions):
        raise InputError(f"'states' has {len(states)} rows but 'actions' has {len(actions)}", where)
    obs = {k: v[()] for k, v in group["obs"].items()} if "obs" in group else {}
    for key, value in obs.items():
        if len(value) != len(actions):
            raise InputError(f"obs/{key} has {len(value)} rows but 'actions' has {len(actions)}", where)
    success = bool(group.attrs["success"]) if "success" in group.attrs else None
    contact = group["contact"][()] if "contact" in group else None
    info = json.loads(group.attrs["modeground"]) if "modeground" in group.attrs else {}
    model_file = group.attrs.get("model_file", "")
    return Trajectory(obs, actions, states, success, contact, str(model_file), info)
