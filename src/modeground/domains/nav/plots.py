"""The 2D task's figures: task maps, perturbed replays, learned mode maps, episodes."""

from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from modeground.domains.nav.task import PolygonTask  # noqa: E402
from modeground.io import atomic_path  # noqa: E402
from modeground.plots import mode_colors, save_figure  # noqa: E402


def _draw_modes(ax, task: PolygonTask, modes: np.ndarray, resolution: int, alpha: float = 1.0) -> None:
    (x0, x1), (y0, y1) = task.bounds
    ax.imshow(modes.reshape(resolution, resolution), origin="lower", extent=(x0, x1, y0, y1), alpha=alpha,
              cmap=mode_colors(task.num_modes), vmin=0, vmax=task.num_modes - 1, interpolation="nearest")
    ax.set_aspect("equal")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)


def plot_task(task: PolygonTask, demos: np.ndarray, path: str | Path, resolution: int = 200) -> None:
    """Ground-truth modes with the demonstrations ``demos: (M, T, 2)``."""
    fig, ax = plt.subplots(figsize=(5, 5))
    _, _, grid = task.grid(resolution)
    _draw_modes(ax, task, task.true_modes(grid), resolution)
    for demo in demos:
        ax.plot(demo[:, 0], demo[:, 1], "-", color="black", lw=1.2)
        ax.plot(*demo[0], "o", color="black", ms=4)
    ax.set_title(f"{task.num_modes}-mode task and {len(demos)} demonstrations")
    save_figure(fig, path)


def plot_replays(task: PolygonTask, states: np.ndarray, success: np.ndarray, path: str | Path,
                 per_panel: int = 40, resolution: int = 200) -> None:
    """Successful and failing perturbed replays side by side."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 5))
    _, _, grid = task.grid(resolution)
    truth = task.true_modes(grid)
    for ax, label, color, name in ((axes[0], True, "tab:green", "successful"), (axes[1], False, "tab:red", "failing")):
        _draw_modes(ax, task, truth, resolution)
        for traj in states[success == label][:per_panel]:
            ax.plot(traj[:, 0], traj[:, 1], "-", color=color, lw=0.6, alpha=0.7)
        ax.set_title(f"{name} replays ({int((success == label).sum())} in all, {per_panel} shown)")
    save_figure(fig, path)


def plot_mode_map(task: PolygonTask, predicted: np.ndarray, path: str | Path, overlap: float, miou: float,
                  title: str = "learned", resolution: int = 200, entropy: np.ndarray | None = None) -> None:
    """The learned mode map ``predicted: (R*R,)`` beside the ground truth; given the
    classifier's predictive ``entropy: (R*R,)`` (nats), a third panel with the learned map
    faded to white where it is unsure (white: log K, a uniform belief)."""
    fig, axes = plt.subplots(1, 2 if entropy is None else 3, figsize=(10 if entropy is None else 15, 5))
    _, _, grid = task.grid(resolution)
    _draw_modes(axes[0], task, task.true_modes(grid), resolution)
    axes[0].set_title("ground truth")
    _draw_modes(axes[1], task, predicted, resolution)
    axes[1].set_title(f"{title}: overlap {overlap:.3f}, mIoU {miou:.3f}")
    if entropy is not None:
        _draw_modes(axes[2], task, predicted, resolution)
        fade = np.clip(entropy / np.log(task.num_modes), 0.0, 1.0).reshape(resolution, resolution)
        white = np.ones((resolution, resolution, 4))
        white[..., 3] = fade
        (x0, x1), (y0, y1) = task.bounds
        axes[2].imshow(white, origin="lower", extent=(x0, x1, y0, y1), interpolation="nearest")
        axes[2].set_title(f"{title}, faded by entropy (max {float(entropy.max()):.2f} nats)")
    save_figure(fig, path)


def plot_mode_maps(task: PolygonTask, maps: dict[str, tuple[np.ndarray, float]], path: str | Path,
                   resolution: int = 200) -> None:
    """A row of mode maps, ``maps[name] = (predicted (R*R,), overlap)``: method vs ablations."""
    fig, axes = plt.subplots(1, len(maps), figsize=(4 * len(maps), 4.2))
    for ax, (name, (predicted, overlap)) in zip(np.atleast_1d(axes), maps.items()):
        _draw_modes(ax, task, predicted, resolution)
        ax.set_title(f"{name}\noverlap {overlap:.3f}", fontsize=10)
    save_figure(fig, path)


def _draw_episode(ax, task: PolygonTask, states: np.ndarray, predicted: np.ndarray, jumps: np.ndarray) -> None:
    """``states: (T, 2)`` as dots coloured by ``predicted: (T,)``; teleports (``jumps: (T-1,)
    bool``, between t and t+1) dashed; true polygons outlined."""
    for vertices in task.polygons:
        closed = np.vstack([vertices, vertices[:1]])
        ax.plot(closed[:, 0], closed[:, 1], "-", color="black", lw=0.8)
    for t in np.flatnonzero(jumps):
        ax.plot(states[t : t + 2, 0], states[t : t + 2, 1], "--", color="gray", lw=0.8)
    ax.scatter(states[:, 0], states[:, 1], c=predicted, cmap=mode_colors(task.num_modes), vmin=0,
               vmax=task.num_modes - 1, s=12, edgecolors="black", linewidths=0.3, zorder=3)
    ax.plot(*states[0], "o", color="black", ms=6, zorder=4)


def plot_episode(task: PolygonTask, states: np.ndarray, predicted: np.ndarray, path: str | Path,
                 title: str, failure_step: int | None = None, predicted_map: np.ndarray | None = None,
                 resolution: int = 200) -> None:
    """One rollout over the classifier's mode map (``predicted_map: (R*R,)``, what the policy
    sees), coloured by predicted mode, the step of an invalid transition marked."""
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    if predicted_map is not None:
        _draw_modes(ax, task, predicted_map, resolution, alpha=0.35)
    jumps = np.linalg.norm(np.diff(states, axis=0), axis=-1) > 0.2
    _draw_episode(ax, task, states, predicted, jumps)
    if failure_step is not None:
        ax.plot(*states[failure_step], "X", color="red", ms=14, mec="black", zorder=5)
    ax.set_title("\n".join(textwrap.wrap(title, 70)), fontsize=8)
    save_figure(fig, path)


def save_episode_animation(task: PolygonTask, states: np.ndarray, predicted: np.ndarray, path: str | Path,
                           predicted_map: np.ndarray | None = None, frames: int = 120, resolution: int = 200) -> None:
    """A GIF (or MP4, with ffmpeg installed) of one rollout ``states: (T, 2)``."""
    from matplotlib.animation import FFMpegWriter, FuncAnimation, PillowWriter

    path = Path(path)
    if path.suffix not in (".gif", ".mp4"):
        raise ValueError("a video must be .gif or .mp4")
    fig, ax = plt.subplots(figsize=(5, 5))
    if predicted_map is not None:
        _draw_modes(ax, task, predicted_map, resolution, alpha=0.35)
    (x0, x1), (y0, y1) = task.bounds
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ends = np.unique(np.linspace(1, len(states), min(frames, len(states))).astype(int))
    jumps = np.linalg.norm(np.diff(states, axis=0), axis=-1) > 0.2

    def draw(end: int):
        for artist in list(ax.lines) + list(ax.collections):
            artist.remove()
        _draw_episode(ax, task, states[:end], predicted[:end], jumps[: end - 1])
        ax.set_title(f"step {end - 1}, predicted mode {predicted[end - 1]}", fontsize=9)

    animation = FuncAnimation(fig, draw, frames=ends)
    writer = PillowWriter(fps=20) if path.suffix == ".gif" else FFMpegWriter(fps=20)
    with atomic_path(path) as tmp:
        animation.save(str(tmp), writer=writer)
    plt.close(fig)


