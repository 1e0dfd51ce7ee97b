"""The grounding classifier phi: an MLP with a softmax over K modes, H hypotheses at once.

The H hypotheses are independent MLPs evaluated as one batched matmul per layer, so
training ten of them costs little more than one on a CPU.  A checkpoint is a
``model.safetensors`` (weights + input normalisation) and a ``model.json`` (architecture);
loading needs nothing from training.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from torch import nn

from modeground.errors import InputError
from modeground.io import atomic_path, write_json_atomic
from modeground.nn import batched_forward, batched_layers


@dataclass(frozen=True)
class ClassifierConfig:
    input_dim: int
    num_modes: int
    hidden: tuple[int, ...] = (64, 64)
    heads: int = 1
    feature_names: tuple[str, ...] = ()


class ModeClassifier(nn.Module):
    """``forward(states: (..., D)) -> logits (H, ..., K)``; ``beliefs`` applies the softmax."""

    def __init__(self, config: ClassifierConfig, seed: int = 0):
        super().__init__()
        self.config = config
        sizes = (config.input_dim, *config.hidden, config.num_modes)
        self.weights, self.biases = batched_layers(sizes, config.heads, seed)
        self.register_buffer("input_mean", torch.zeros(config.input_dim))
        self.register_buffer("input_scale", torch.ones(config.input_dim))

    @property
    def device(self) -> torch.device:
        return self.input_mean.device

    def shared_parameters(self) -> list[nn.Parameter]:
        """Parameters without a dimension of hypotheses: none (every layer is batched)."""
        return []

    def set_normalization(self, states: np.ndarray) -> None:
        """Standardise inputs with the mean and spread of ``states: (M, D)``."""
        states = torch.as_tensor(states, dtype=torch.float32)
        self.input_mean.copy_(states.mean(0))
        self.input_scale.copy_(states.std(0).clamp_min(1e-6))

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        lead = states.shape[:-1]
        x = ((states - self.input_mean) / self.input_scale).reshape(1, -1, states.shape[-1])
        x = batched_forward(x.expand(self.config.heads, -1, -1), self.weights, self.biases)
        return x.reshape(self.config.heads, *lead, self.config.num_modes)

    def beliefs(self, states: torch.Tensor) -> torch.Tensor:
        return torch.softmax(self.forward(states), dim=-1)

    def keep_head(self, head: int) -> ModeClassifier:
        """A one-hypothesis classifier holding hypothesis ``head``."""
        config = ClassifierConfig(**{**asdict(self.config), "heads": 1})
        single = ModeClassifier(config)
        with torch.no_grad():
            for dst, src in zip(single.weights, self.weights):
                dst.copy_(src[head : head + 1])
            for dst, src in zip(single.biases, self.biases):
                dst.copy_(src[head : head + 1])
            single.input_mean.copy_(self.input_mean)
            single.input_scale.copy_(self.input_scale)
        return single

    @torch.no_grad()
    def predict(self, states: np.ndarray, head: int = 0, batch: int = 65536) -> np.ndarray:
        """``states: (..., D)`` -> ``(...) int64`` most likely mode under hypothesis ``head``."""
        states = np.asarray(states, dtype=np.float32)
        flat = torch.from_numpy(states.reshape(-1, states.shape[-1]))
        device = self.input_mean.device
        out = [self.forward(flat[i : i + batch].to(device))[head].argmax(-1).cpu() for i in range(0, len(flat), batch)]
        return torch.cat(out).numpy().reshape(states.shape[:-1])

    # --- checkpoints -------------------------------------------------------------------

    def save(self, directory: str | Path) -> None:
        save_checkpoint(self, directory, "mlp")

    @classmethod
    def load(cls, directory: str | Path) -> ModeClassifier:
        raw, tensors = read_checkpoint(directory)
        model = cls(ClassifierConfig(**{**raw, "hidden": tuple(raw["hidden"]),
                                        "feature_names": tuple(raw.get("feature_names", ()))}))
        model.load_state_dict(tensors)
        return model


def save_checkpoint(model: nn.Module, directory: str | Path, kind: str) -> None:
    """``model``'s weights in ``directory/model.safetensors`` and its kind and config (a
    dataclass) in ``model.json``, each written atomically."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    with atomic_path(directory / "model.safetensors") as tmp:
        save_file(tensors, str(tmp))
    write_json_atomic(directory / "model.json", {"kind": kind, **asdict(model.config)})


def read_checkpoint(directory: str | Path) -> tuple[dict, dict[str, torch.Tensor]]:
    """What :func:`save_checkpoint` wrote: the config's fields (kind left out) and the weights."""
    directory = Path(directory)
    for name in ("model.json", "model.safetensors"):
        if not (directory / name).is_file():
            raise InputError(f"no {name} here; expected a model directory written by 'modeground train'", str(directory))
    raw = json.loads((directory / "model.json").read_text())
    raw.pop("kind", None)
    return raw, load_file(str(directory / "model.safetensors"))


class DynamicsModel(nn.Module):
    """psi of Eq. 3, per hypothesis and mode: an affine map from the state change
    ``d = s_t - s_{t-1}`` and the state ``s = s_t`` to the next change ``s_{t+1} - s_t``
    (all normalised), ``psi_k(d, s) = A_k d + B_k s + c_k``; with ``with_state=False``,
    the paper's ``psi_k(d) = A_k d + c_k``.

    The paper's psi sees ``d`` alone, which models motion that keeps going or dies away
    but not motion headed for a place. ``B_k s + c_k = B_k (s - g_k)`` pulls toward a
    fixed point of the mode's own (its pseudo-attractor), so modes can also split where
    the hand's target changes; on Square it brings the learned contact boundary from 14
    steps late to 2 (history/manipulation-measurements.md). Starts as "keep moving as
    before" (A = I, B = 0, c = 0), so modes differ where motion changes: an object that
    starts moving with the hand, a gripper that stops closing on it.

    With ``controls`` C, ``d`` is instead the change ``u_{t+1} - u_t`` of C actuated
    features (the hand, the gripper) over the step predicted, and A starts at zero: a mode
    says how the rest of the state answers the robot's own motion. Meta-World's hand
    follows its target smoothly, so "keep moving as before" predicts an object at rest and
    one carried alike, and the reach and carry modes did not part; "moves with the hand" or
    "stays where it is" parts them (docs/metaworld.md).

    ``weight (A): (H, K, D, D)`` (``(H, K, D, C)`` with controls), ``state_weight (B): (H,
    K, D, D)`` or None, ``bias (c): (H, K, D)``; used in training only."""

    def __init__(self, heads: int, num_modes: int, dim: int, with_state: bool = True, controls: int | None = None):
        super().__init__()
        self.controls = controls
        first = torch.eye(dim) if controls is None else torch.zeros(dim, controls)
        self.weight = nn.Parameter(first.expand(heads, num_modes, *first.shape).clone())
        self.state_weight = nn.Parameter(torch.zeros(heads, num_modes, dim, dim)) if with_state else None
        self.bias = nn.Parameter(torch.zeros(heads, num_modes, dim))

    def forward(self, deltas: torch.Tensor, states: torch.Tensor) -> torch.Tensor:
        """``deltas: (..., D)`` (``(..., C)`` with controls), ``states: (..., D)`` -> ``(H, ..., K, D)``.

        One matmul of ``[d, s, 1]`` with ``[A, B, c]`` per hypothesis
        (history/manipulation-measurements.md, "Training speed")."""
        lead, dim = deltas.shape[:-1], self.bias.shape[-1]
        parts, inputs = [self.weight], [deltas]
        if self.state_weight is not None:
            parts.append(self.state_weight)
            inputs.append(states)
        parts.append(self.bias[..., None])
        inputs.append(torch.ones_like(deltas[..., :1]))
        maps = torch.cat(parts, -1)  # (H, K, D, E)
        heads, modes = maps.shape[:2]
        flat = torch.cat(inputs, -1).reshape(-1, maps.shape[-1])  # (L, E)
        predicted = torch.matmul(flat, maps.reshape(heads, modes * dim, -1).transpose(1, 2))  # (H, L, K D)
        return predicted.reshape(heads, *lead, modes, dim)

    def keep_head(self, head: int) -> DynamicsModel:
        _, modes, dim, seen = self.weight.shape
        single = DynamicsModel(1, modes, dim, self.state_weight is not None, None if self.controls is None else seen)
        with torch.no_grad():
            for name, parameter in single.named_parameters():
                parameter.copy_(getattr(self, name)[head : head + 1])
        return single
