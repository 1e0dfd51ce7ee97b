"""Camera images of trajectories in HDF5, each distinct image stored once and read lazily.

A replay repeats its demonstration outside the perturbed span, so most of a replay set's
images are images of another trajectory too (2D navigation: about 70 %). A frame file
keeps the distinct ones, ``pixels: (F, H, W, C) uint8``, chunked by ``CHUNK`` images and
compressed, with the SHA-256 ``digest`` of what they were made from as an attribute, so
that a rerun finds them made and a changed input is noticed. :class:`FrameReader` reads
rows in batches a chunk at a time, and keeps the chunks it read in a cache of bounded
size: a training set that fits the cache is read from disk once, and one that does not
stays within the memory it was given.
"""

from __future__ import annotations

from collections import OrderedDict
from pathlib import Path
from typing import Callable, Protocol

import h5py
import numpy as np

from modeground.errors import InputError
from modeground.io import atomic_path


class Camera(Protocol):
    """What renders a domain's states as the images a classifier reads (2D navigation:
    :class:`~modeground.domains.nav.render.TopDownCamera`; robosuite:
    :class:`~modeground.domains.robosuite.cameras.SceneCamera`), and the proprioceptive
    features it reads beside them (``proprio_width`` of them; none on the 2D task).
    ``views`` camera views are stacked along the channels."""

    shape: tuple[int, int, int]  # (H, W, C)
    views: int
    proprio_width: int
    # whether render() takes any state in the box the training states span (a 2D table seen from
    # above), not only states it has recorded (a simulator's scenes); False where a camera lacks it
    renders_any_state: bool

    def render(self, states: np.ndarray) -> np.ndarray:
        """``states: (..., D)`` -> ``(..., H, W, C) uint8``."""

    def proprio(self, states: np.ndarray) -> np.ndarray:
        """``states: (..., D)`` -> ``(..., P) float32``."""


def observe(camera: Camera, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What an image classifier reads of ``states: (B, D)``: images ``(B, H, W, C) uint8``
    and proprioception ``(B, P) float32``."""
    return camera.render(states), np.asarray(camera.proprio(states), np.float32)


CHUNK = 256  # images per HDF5 chunk: a batch's scattered rows touch few chunks, each a few MB at most


def write_frames(path: Path, count: int, shape: tuple[int, int, int], make: Callable[[int, int], np.ndarray],
                 digest: str, batch: int = 8192) -> None:
    """Writes ``count`` images of ``shape`` atomically, ``make(start, stop) -> (stop - start,
    *shape) uint8`` giving them a batch at a time (so that no more than a batch is in memory)."""
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            pixels = f.create_dataset("pixels", shape=(count, *shape), dtype=np.uint8,
                                      chunks=(min(CHUNK, max(count, 1)), *shape), compression="gzip",
                                      compression_opts=1, shuffle=True)
            for start in range(0, count, batch):
                pixels[start:start + batch] = make(start, min(start + batch, count))
            f.attrs["digest"] = digest


def frames_digest(path: Path) -> str | None:
    """The digest a frame file was written with; None where there is no readable one."""
    try:
        with h5py.File(path, "r") as f:
            return str(f.attrs["digest"])
    except (OSError, KeyError):
        return None


class FrameReader:
    """Rows of a frame file's ``pixels``, read a chunk at a time; ``cache_bytes`` bounds
    the decoded chunks kept (least recently used out first)."""

    def __init__(self, path: Path, cache_bytes: int = 2 << 30):
        try:
            self.file = h5py.File(path, "r")
            self.pixels = self.file["pixels"]
        except (OSError, KeyError) as err:
            raise InputError(f"not a frame file with a 'pixels' dataset ({err})", str(path)) from None
        self.chunk = self.pixels.chunks[0]
        self.cache: OrderedDict[int, np.ndarray] = OrderedDict()
        self.cache_chunks = max(1, cache_bytes // max(1, self.chunk * int(np.prod(self.pixels.shape[1:]))))

    def __len__(self) -> int:
        return len(self.pixels)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(self.pixels.shape[1:])

    def read(self, rows: np.ndarray) -> np.ndarray:
        """``rows: (B,) int`` -> ``(B, H, W, C) uint8`` in the order given."""
        rows = np.asarray(rows, dtype=np.int64)
        out = np.empty((len(rows), *self.shape), dtype=np.uint8)
        blocks = rows // self.chunk
        for block in np.unique(blocks):
            where = np.flatnonzero(blocks == block)
            out[where] = self._block(int(block))[rows[where] - block * self.chunk]
        return out

    def _block(self, block: int) -> np.ndarray:
        if block in self.cache:
            self.cache.move_to_end(block)
            return self.cache[block]
        data = self.pixels[block * self.chunk:(block + 1) * self.chunk]
        self.cache[block] = data
        if len(self.cache) > self.cache_chunks:
            self.cache.popitem(last=False)
        return data

    def close(self) -> None:
        self.file.close()
