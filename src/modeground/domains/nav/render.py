"""The 2D task seen from above, as the paper's real-robot version records it: a top-down
RGB image of the table with its coloured polygons and the end effector.

Rendering is batched in NumPy, with no GUI and no per-image Python loop: the table is
drawn once (each pixel centre's true mode, in the mode colours of the plots), and each
image is a copy of it with the end effector blended in over a small window around its
position. The marker is a disc whose edge is anti-aliased (a pixel's cover is
``clip(r + 0.5 - d, 0, 1)`` at distance ``d`` from the centre), so that where it is is
visible below a pixel, as a real camera's blur shows it.

Image rows run from the top of the table (largest y) down, columns from the left.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from modeground.domains.nav.task import PolygonTask
from modeground.plots import mode_colors

MARKER_COLOUR = np.array([20.0, 20.0, 20.0])  # the end effector: near black, unlike any mode colour


@dataclass
class TopDownCamera:
    """``render(states: (..., 2)) -> (..., size, size, 3) uint8`` images of ``task``.

    ``marker_radius`` is in pixels; the default 64-pixel image of a 16 x 16 table has
    0.25 units per pixel, so the default end effector is 1.5 units across. Why that size:
    the CNN's keypoints are expected positions over 4 x 4-pixel cells, and a marker that
    spans two or three cells moves them smoothly as it moves; one 3 pixels across moved
    them a cell at a time, and the 5-mode mIoU of development seed 10 was 0.47 against
    0.62 (docs/pixels.md)."""

    task: PolygonTask
    size: int = 64
    marker_radius: float = 3.0
    views = 1
    proprio_width = 0  # the image is the whole state
    renders_any_state = True

    def __post_init__(self) -> None:
        self.table = self._table()

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.size, self.size, 3

    def proprio(self, states: np.ndarray) -> np.ndarray:
        return np.zeros((*np.shape(states)[:-1], 0), np.float32)

    def pixel_centres(self) -> np.ndarray:
        """``(size, size, 2)`` the (x, y) table position of each pixel's centre."""
        (x0, x1), (y0, y1) = self.task.bounds
        cols = x0 + (np.arange(self.size) + 0.5) * (x1 - x0) / self.size
        rows = y1 - (np.arange(self.size) + 0.5) * (y1 - y0) / self.size
        gx, gy = np.meshgrid(cols, rows)
        return np.stack([gx, gy], axis=-1)

    def pixel_of(self, states: np.ndarray) -> np.ndarray:
        """``states: (..., 2)`` -> ``(..., 2)`` float (row, column) pixel coordinates, in units
        where pixel (i, j) spans ``[i, i + 1) x [j, j + 1)``."""
        (x0, x1), (y0, y1) = self.task.bounds
        states = np.asarray(states, dtype=np.float64)
        col = (states[..., 0] - x0) / (x1 - x0) * self.size
        row = (y1 - states[..., 1]) / (y1 - y0) * self.size
        return np.stack([row, col], axis=-1)

    def _table(self) -> np.ndarray:
        """``(size, size, 3) uint8``: each pixel in the colour of its centre's true mode."""
        palette = np.rint(mode_colors(self.task.num_modes)(np.arange(self.task.num_modes))[:, :3] * 255.0).astype(np.uint8)
        return palette[self.task.true_modes(self.pixel_centres())]

    def render(self, states: np.ndarray, batch: int = 8192) -> np.ndarray:
        states = np.asarray(states, dtype=np.float64)
        flat = states.reshape(-1, 2)
        out = np.empty((len(flat), *self.shape), dtype=np.uint8)
        for start in range(0, len(flat), batch):
            out[start:start + batch] = self._render_flat(flat[start:start + batch])
        return out.reshape(*states.shape[:-1], *self.shape)

    def _render_flat(self, states: np.ndarray) -> np.ndarray:
        """``states: (B, 2)`` -> ``(B, size, size, 3) uint8``."""
        images = np.repeat(self.table[None], len(states), axis=0)
        reach = int(np.ceil(self.marker_radius + 0.5))
        centre = self.pixel_of(states)                                     # (B, 2)
        offsets = np.arange(-reach, reach + 1)
        rows = np.floor(centre[:, 0])[:, None, None].astype(np.int64) + offsets[None, :, None]   # (B, W, 1)
        cols = np.floor(centre[:, 1])[:, None, None].astype(np.int64) + offsets[None, None, :]   # (B, 1, W)
        distance = np.hypot(rows + 0.5 - centre[:, 0, None, None], cols + 0.5 - centre[:, 1, None, None])
        cover = np.clip(self.marker_radius + 0.5 - distance, 0.0, 1.0)   # (B, W, W)
        rows, cols = np.broadcast_arrays(rows, cols)
        inside = (rows >= 0) & (rows < self.size) & (cols >= 0) & (cols < self.size) & (cover > 0)
        which = np.broadcast_to(np.arange(len(states))[:, None, None], inside.shape)[inside]
        r, c, a = rows[inside], cols[inside], cover[inside][:, None]
        images[which, r, c] = np.rint(images[which, r, c] * (1 - a) + MARKER_COLOUR * a).astype(np.uint8)
        return images
