"""Figures every domain shares: mode colours, segmentation bars, policy success rates.

A domain's own figures (its maps, its scenes) live in its folder and use these colours.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402

from modeground.io import atomic_path  # noqa: E402


def mode_colors(num_modes: int) -> ListedColormap:
    base = plt.get_cmap("tab10")
    return ListedColormap([(0.93, 0.93, 0.93)] + [base(k % 10) for k in range(num_modes - 1)])


def save_figure(fig, path: str | Path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=130, bbox_inches="tight", format=Path(path).suffix.lstrip(".") or "png")
    plt.close(fig)


def plot_method_segmentations(true: np.ndarray, predictions: dict[str, np.ndarray], lengths: np.ndarray,
                              num_modes: int, path: str | Path, mode_names: list[str] | None = None,
                              demos: int = 4, entropy: np.ndarray | None = None) -> None:
    """For each of the first ``demos`` demonstrations, the true modes and each method's
    prediction as colour bars (the paper's appendix figure). ``true`` and every
    prediction are ``(N, T) int``; steps past ``lengths`` are left blank. ``entropy: (N, T)``
    (the first method's predictive entropy, nats) adds a grey strip under the bars, black
    at log K (a uniform belief)."""
    rows = ["ground truth", *predictions] + ([f"{next(iter(predictions))} entropy"] if entropy is not None else [])
    shown = min(demos, len(true))
    fig, axes = plt.subplots(shown, 1, figsize=(9, (0.28 * len(rows) + 0.35) * shown + 0.6), squeeze=False)
    cmap = mode_colors(num_modes)
    for i, ax in enumerate(axes[:, 0]):
        n = int(lengths[i])
        bars = np.stack([true[i, :n]] + [predictions[name][i, :n] for name in predictions]).astype(float)
        ax.imshow(bars, aspect="auto", cmap=cmap, vmin=0, vmax=num_modes - 1, interpolation="nearest",
                  extent=(-0.5, n - 0.5, len(bars) - 0.5, -0.5))
        if entropy is not None:
            ax.imshow(entropy[i:i + 1, :n], aspect="auto", cmap="Greys", vmin=0, vmax=np.log(num_modes),
                      interpolation="nearest", extent=(-0.5, n - 0.5, len(bars) + 0.5, len(bars) - 0.5))
        ax.set_xlim(-0.5, n - 0.5)
        ax.set_ylim(len(rows) - 0.5, -0.5)
        ax.set_yticks(range(len(rows)), rows, fontsize=7)
        ax.set_title(f"demonstration {i} ({n} steps)", fontsize=8, loc="left")
        ax.tick_params(axis="x", labelsize=7)
    axes[-1, 0].set_xlabel("time step")
    names = mode_names or [f"mode {k}" for k in range(num_modes)]
    handles = [plt.Rectangle((0, 0), 1, 1, color=cmap(k)) for k in range(num_modes)]
    fig.legend(handles, names, loc="upper center", ncol=num_modes, fontsize=7, bbox_to_anchor=(0.5, 1.0 + 0.02))
    fig.tight_layout()
    save_figure(fig, path)


def plot_policy_success(block: dict, path: str | Path) -> None:
    """Success with and without perturbations per method, standard errors as bars."""
    names = list(block)
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(1.6 * len(names) + 2, 3.5))
    for offset, key, label in ((-0.2, "", "unperturbed"), (0.2, "_perturbed", "perturbed")):
        ax.bar(x + offset, [block[n][f"success{key}"] for n in names], width=0.4, label=label,
               yerr=[block[n][f"stderr{key}"] for n in names], capsize=3)
    ax.set_xticks(x, names)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate")
    ax.legend(loc="lower right", fontsize=8)
    save_figure(fig, path)
