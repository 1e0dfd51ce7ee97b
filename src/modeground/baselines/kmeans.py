"""The clustering baseline (paper Fig. 4e): k-means++ on the states of successful
trajectories (``fit_grounding`` gives it those of the training set).

Clusters carry no mode identity, so they are numbered by when the trajectories visit
them on average, as a fraction of each one's length: the earliest becomes mode 0, the
latest mode K-1.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from sklearn.cluster import KMeans

from modeground.data import TrajectorySet
from modeground.io import atomic_path, write_json_atomic


class KMeansSegmenter:
    def __init__(self, num_modes: int, seed: int = 0):
        self.num_modes = num_modes
        self.seed = seed
        self.centres: np.ndarray | None = None  # (K, D), row k = mode k

    def fit(self, trajectories: TrajectorySet) -> KMeansSegmenter:
        """Clusters the valid steps of ``trajectories`` (successful ones). Padding is left
        out of the clusters and of the time order: padded rows repeat a trajectory's last
        state, so a short trajectory's end would count once per padded step."""
        valid, lengths = trajectories.mask, trajectories.lengths
        steps = np.arange(trajectories.states.shape[1])[None]
        progress = (steps / np.maximum(lengths[:, None] - 1, 1))[valid]
        kmeans = KMeans(self.num_modes, init="k-means++", n_init=10, random_state=self.seed)
        labels = kmeans.fit_predict(trajectories.states[valid])
        mean_time = np.array([progress[labels == k].mean() for k in range(self.num_modes)])
        self.centres = kmeans.cluster_centers_[np.argsort(mean_time)]
        return self

    def predict(self, states: np.ndarray) -> np.ndarray:
        """``states: (..., D)`` -> ``(...) int64`` index of the nearest centre."""
        flat = states.reshape(-1, states.shape[-1])
        dist = ((flat[:, None, :] - self.centres[None]) ** 2).sum(-1)
        return dist.argmin(1).reshape(states.shape[:-1])

    def save(self, directory: str | Path) -> None:
        directory = Path(directory)
        with atomic_path(directory / "model.safetensors") as tmp:
            save_file({"centres": torch.from_numpy(self.centres.astype(np.float32))}, str(tmp))
        write_json_atomic(directory / "model.json", {"kind": "kmeans", "num_modes": self.num_modes, "seed": self.seed})

    @classmethod
    def load(cls, directory: str | Path, meta: dict) -> KMeansSegmenter:
        model = cls(meta["num_modes"], meta["seed"])
        model.centres = load_file(str(Path(directory) / "model.safetensors"))["centres"].numpy().astype(np.float64)
        return model
