"""Behaviour cloning: MLPs from a state to the demonstration's next-step displacement.

Many regressors (training seeds, or seeds x modes) train at once as one batched MLP,
each on its own dataset: ``fit_regressors`` pads the datasets to one length and masks
the padding out of the loss. They train on CUDA when there is one and answer on the
device they trained on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from modeground.nn import batched_forward, batched_layers, pick_device


@dataclass(frozen=True)
class BCConfig:
    hidden: tuple[int, ...] = (64, 64)
    epochs: int = 400
    lr: float = 3e-3
    weight_decay: float = 1e-5
    batch_size: int | None = None  # rows per update, drawn per regressor; None: every row (full batch)


class Regressors(nn.Module):
    """H MLPs ``(D,) -> (O,)``, each with its own input and output normalisation;
    ``forward(x: (H, N, D)) -> (H, N, O)``."""

    def __init__(self, members: int, input_dim: int, output_dim: int, hidden=(64, 64), seed: int = 0):
        super().__init__()
        self.weights, self.biases = batched_layers((input_dim, *hidden, output_dim), members, seed)
        self.register_buffer("x_mean", torch.zeros(members, 1, input_dim))
        self.register_buffer("x_scale", torch.ones(members, 1, input_dim))
        self.register_buffer("y_scale", torch.ones(members, 1, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return batched_forward((x - self.x_mean) / self.x_scale, self.weights, self.biases) * self.y_scale

    @torch.no_grad()
    def predict(self, states: np.ndarray, members: np.ndarray) -> np.ndarray:
        """``states: (N, D)``, ``members: (N,)`` which regressor answers each -> ``(N, O)``."""
        x = torch.as_tensor(states, dtype=torch.float32, device=self.x_mean.device)
        out = np.zeros((len(x), self.weights[-1].shape[-1]), dtype=np.float32)
        for member in np.unique(members):
            rows = np.flatnonzero(members == member)
            out[rows] = self.forward_member(int(member), x[rows]).cpu().numpy()
        return out

    def forward_member(self, member: int, x: torch.Tensor) -> torch.Tensor:
        weights = [w[member : member + 1] for w in self.weights]
        biases = [b[member : member + 1] for b in self.biases]
        scaled = (x[None] - self.x_mean[member : member + 1]) / self.x_scale[member : member + 1]
        return (batched_forward(scaled, weights, biases) * self.y_scale[member : member + 1])[0]


def fit_regressors(inputs: list[np.ndarray], targets: list[np.ndarray], config: BCConfig = BCConfig(),
                   seeds: list[int] | None = None, device: torch.device | str | None = None,
                   shared_inputs: np.ndarray | None = None) -> Regressors:
    """One regressor per dataset ``inputs[h]: (N_h, D)`` -> ``targets[h]: (N_h, O)``, Adam on
    ``device`` (default :func:`~modeground.nn.pick_device`), where the returned model stays;
    regressor h is initialised from ``seeds[h]`` (default h). Each normalises its inputs by
    its own data's mean and spread, or, given ``shared_inputs: (N, D)``, all by those rows'
    (a mode's states can be nearly constant in a feature, and its own spread would turn a
    centimetre off the demonstrations into many deviations)."""
    members, dim, out_dim = len(inputs), inputs[0].shape[1], targets[0].shape[1]
    longest = max(1, max(len(x) for x in inputs))
    x = np.zeros((members, longest, dim), np.float32)
    y = np.zeros((members, longest, out_dim), np.float32)
    mask = np.zeros((members, longest), np.float32)
    for h, (xs, ys) in enumerate(zip(inputs, targets)):
        x[h, : len(xs)], y[h, : len(ys)], mask[h, : len(xs)] = xs, ys, 1.0
    seeds = list(range(members)) if seeds is None else seeds
    model = Regressors(members, dim, out_dim, config.hidden, seed=0)
    for h, seed in enumerate(seeds):  # each member's own initial weights
        single = Regressors(1, dim, out_dim, config.hidden, seed=seed)
        with torch.no_grad():
            for dst, src in zip([*model.weights, *model.biases], [*single.weights, *single.biases]):
                dst[h].copy_(src[0])
    _set_scales(model, x, y, mask)
    if shared_inputs is not None:
        with torch.no_grad():
            model.x_mean[:] = torch.from_numpy(shared_inputs.mean(0).astype(np.float32))
            model.x_scale[:] = torch.from_numpy(shared_inputs.std(0).clip(1e-3).astype(np.float32))
    device = torch.device(device) if device is not None else pick_device()
    model.to(device)
    x_t, y_t, m_t = (torch.from_numpy(a).to(device) for a in (x, y, mask))
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    for batch in _batches(mask, config, seeds[0] if seeds else 0):
        optimizer.zero_grad()
        xb, yb, mb = (x_t, y_t, m_t) if batch is None else (_rows(x_t, batch), _rows(y_t, batch), _rows(m_t, batch))
        error = ((model(xb) - yb) / model.y_scale).pow(2).sum(-1)
        ((error * mb).sum(1) / mb.sum(1).clamp_min(1.0)).sum().backward()
        optimizer.step()
    return model


def _batches(mask: np.ndarray, config: BCConfig, seed: int):
    """Per update: None (full batch), or ``(H, B)`` row indices, each regressor's own rows
    shuffled once per epoch; an epoch is the longest dataset's pass."""
    if config.batch_size is None:
        yield from (None for _ in range(config.epochs))
        return
    rng = np.random.default_rng(seed)
    counts = np.maximum(mask.sum(1).astype(int), 1)
    updates = int(np.ceil(counts.max() / config.batch_size))
    for _ in range(config.epochs):
        order = [rng.permutation(np.resize(rng.permutation(n), updates * config.batch_size)) for n in counts]
        for u in range(updates):
            yield torch.from_numpy(np.stack([o[u * config.batch_size:(u + 1) * config.batch_size] for o in order]))


def _rows(tensor: torch.Tensor, batch: torch.Tensor) -> torch.Tensor:
    index = batch.to(tensor.device)
    return torch.gather(tensor, 1, index.view(*index.shape, *([1] * (tensor.dim() - 2))).expand(
        *index.shape, *tensor.shape[2:]))


def _set_scales(model: Regressors, x: np.ndarray, y: np.ndarray, mask: np.ndarray) -> None:
    with torch.no_grad():
        for h in range(len(x)):
            rows = mask[h] > 0
            if rows.sum() < 2:
                continue
            model.x_mean[h, 0] = torch.from_numpy(x[h, rows].mean(0))
            model.x_scale[h, 0] = torch.from_numpy(x[h, rows].std(0).clip(1e-3))
            model.y_scale[h, 0, 0] = float(np.sqrt((y[h, rows] ** 2).sum(-1).mean()).clip(1e-6))


def mode_datasets(x: np.ndarray, y: np.ndarray, in_mode: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per mode k the rows ``in_mode[:, k]`` of ``x: (N, D)``, ``y: (N, O)`` (``in_mode: (N, K)
    bool``); a mode with fewer than 2 rows still gets a policy: every row's."""
    per_mode = [(x[in_mode[:, k]], y[in_mode[:, k]]) for k in range(in_mode.shape[1])]
    return [(xs, ys) if len(xs) >= 2 else (x, y) for xs, ys in per_mode]


def fit_mode_regressors(per_mode: list[tuple[np.ndarray, np.ndarray]], seeds: list[int], config: BCConfig,
                        shared_inputs: np.ndarray | None = None) -> Regressors:
    """One regressor per (training seed, mode) on ``per_mode`` (:func:`mode_datasets`):
    member ``s * K + k`` for seed index s, initialised from ``1000 * seeds[s] + k``."""
    return fit_regressors([xs for _ in seeds for xs, _ in per_mode], [ys for _ in seeds for _, ys in per_mode],
                          config, [1000 * s + k for s in seeds for k in range(len(per_mode))],
                          shared_inputs=shared_inputs)


def demo_pairs(states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``states: (M, T, D)`` -> inputs ``(M*(T-1), D)`` and next-step displacements."""
    return states[:, :-1].reshape(-1, states.shape[-1]), np.diff(states, axis=1).reshape(-1, states.shape[-1])


class BCPolicy:
    """Mode-agnostic BC: one regressor per training seed, trained on every demo step."""

    name = "bc"

    def __init__(self, demos: np.ndarray, seeds: list[int], config: BCConfig = BCConfig()):
        x, y = demo_pairs(demos)
        self.model = fit_regressors([x] * len(seeds), [y] * len(seeds), config, seeds)

    def reset(self, members: np.ndarray, states: np.ndarray) -> None:
        self.members = members

    def act(self, index: np.ndarray, states: np.ndarray) -> np.ndarray:
        return self.model.predict(states, self.members[index])
