"""An episode as a video: the agentview camera, with the classifier's mode of every step so
far in a colour bar under it (and the true mode, from the appendix rules, under that)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from modeground.errors import InputError

BAR = 12  # pixels per bar


def mode_colours(num_modes: int) -> np.ndarray:
    """``(K, 3) uint8``: matplotlib's tab10, the colours of the mode plots."""
    from matplotlib import colormaps

    return (np.array([colormaps["tab10"](k % 10)[:3] for k in range(num_modes)]) * 255).astype(np.uint8)


def with_mode_bars(frames: list[np.ndarray], predicted: np.ndarray, true: np.ndarray, num_modes: int) -> np.ndarray:
    """``frames[t]: (H, W, 3)`` -> ``(T, H + 2 BAR, W, 3) uint8``: under frame t, the predicted
    and the true modes of steps 0..t, the whole episode spread across the width."""
    colours = mode_colours(num_modes)
    steps, (height, width) = len(frames), frames[0].shape[:2]
    column_step = np.minimum((np.arange(width) * steps) // width, steps - 1)  # the step each pixel column shows
    out = np.full((steps, height + 2 * BAR, width, 3), 255, np.uint8)
    out[:, :height] = np.stack(frames)
    for t in range(steps):
        shown = column_step <= t
        out[t, height:height + BAR, shown] = colours[predicted[column_step[shown]]][:, None]
        out[t, height + BAR:, shown] = colours[true[column_step[shown]]][:, None]
    return out


def write_video(path: str | Path, frames: np.ndarray, fps: int = 20) -> None:
    """``frames: (T, H, W, 3) uint8`` RGB as an ``.mp4`` (OpenCV's mp4v codec, which robosuite installs)."""
    import cv2

    path = Path(path)
    if path.suffix != ".mp4":
        raise InputError("a robosuite video is written as .mp4", str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (frames.shape[2], frames.shape[1]))
    try:
        for frame in frames:
            writer.write(np.ascontiguousarray(frame[..., ::-1]))
    finally:
        writer.release()
