"""The grounding classifier on camera images: a small CNN encoder shared by H hypotheses'
MLP heads, the same losses as the state classifier (the paper's real-robot 2D task).

Inputs are standardised by the mean image and the spread of the training images, as
the state classifier standardises states: the table is the same in every image, so
what is left is the end effector, which a freshly initialised encoder then sees at once
(without it, a few hundred updates of a plain mode classification did not find the
3-pixel marker; with it, they reach 0.99 on the 2D grid). For a fixed camera over a still
scene the encoder can read each pixel's change from that scene instead of its colour
(``config.background``, :meth:`ImageModeClassifier.change_images`).

The encoder ends in a spatial softmax (each feature map's expected image position, as
robomimic's image encoders and Levine et al.'s visuomotor policies end), so that what
the heads see is where things are in the image, which is what a mode depends on. One
encoder serves every hypothesis: H encoders would cost H times as much on a CPU, where
the convolutions are nearly all of the time; the hypotheses differ in their heads.

Several camera views arrive stacked along the channels, ``views`` of ``C / views`` each;
each view has its own encoder (grouped convolutions: one call, no weights across views),
as robomimic gives each camera its own, since one view's pixels say nothing about where
another's are. Proprioception (``proprio`` low-dimensional features: the end effector's
pose and the gripper, say), standardised like states, joins the keypoints at the heads.

The encoder learns end to end, or is pretrained as a keypoint autoencoder and frozen
(:mod:`~modeground.grounding.keypoints`); then its keypoints are standardised before the
heads (``keypoint_mean``, ``keypoint_scale``; the identity otherwise), and ``heads`` is what
training calls on keypoints computed once.

``forward(images: (..., H, W, C) uint8, proprio: (..., P) float32 | None) -> logits
(heads, ..., K)``. A checkpoint is a
``model.safetensors`` and a ``model.json`` of kind ``"cnn"``, as for the state classifier.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from modeground.errors import InputError
from modeground.grounding.model import read_checkpoint, save_checkpoint
from modeground.nn import batched_forward, batched_layers


@dataclass(frozen=True)
class ImageClassifierConfig:
    """``image_shape``: (H, W, C) of the uint8 images; ``channels``: the convolutions' widths
    (the first a stride-``patch`` patch embedding, the rest 3 x 3); their last width is the
    number of keypoints per view, each giving 2 features to the heads; ``views``: camera
    views stacked along C; ``proprio``: low-dimensional inputs beside the images."""

    image_shape: tuple[int, int, int]
    num_modes: int
    hidden: tuple[int, ...] = (64, 64)
    heads: int = 1
    channels: tuple[int, ...] = (8, 8)
    patch: int = 4
    views: int = 1
    proprio: int = 0
    components: int = 0  # the heads read the keypoints' top principal components, whitened (0: every keypoint)
    background: bool = False  # the encoder reads each pixel's change from a still scene (``change_images``)

    def __post_init__(self) -> None:
        if self.image_shape[2] % self.views:
            raise ValueError(f"{self.image_shape[2]} image channels do not split into {self.views} views")
        numbers = 2 * self.channels[-1] * self.views
        if not 0 <= self.components <= numbers:
            raise InputError(f"option '--keypoint-components' is {self.components}; {self.views} view(s) of "
                             f"{self.channels[-1]} keypoints give 0 to {numbers} numbers")


def input_channels(config: ImageClassifierConfig) -> int:
    """The channels the encoder reads: the image's, or one change per view (``background``)."""
    return config.views if config.background else config.image_shape[2]


def check_image_size(size: int) -> None:
    """Refuses an image side (``--image-size``) the CNN's patch embedding cannot take."""
    patch = ImageClassifierConfig.patch
    if size < 4 * patch or size % patch:
        raise InputError(f"option '--image-size' is {size}; expected a multiple of {patch}, at least {4 * patch} "
                         f"(the CNN's first layer takes {patch} x {patch} patches)")


def spatial_softmax(maps: torch.Tensor, temperature: float = 0.05) -> torch.Tensor:
    """``maps: (B, C, H, W)`` -> ``(B, 2C)`` the expected (row, column) in [-1, 1] of each
    channel's softmax over the image, at ``temperature``.

    Why so low a temperature: a fresh encoder's maps differ by about 1 between the end
    effector's cells and the rest, which at temperature 1 moves the expected position
    by almost nothing, so every image gives the heads nearly the same features and the
    GLiDE losses settle on one mode everywhere before the encoder learns to tell images
    apart (measured: every hypothesis at label accuracy 0.5 after the race). At 0.05 a
    fresh encoder's keypoints already give the end effector's position (linear R^2 0.99),
    and on development seed 10 the 5-mode mIoU was 0.62, against 0.50 at 0.02, where the
    softmax picks one cell and the keypoints move in steps (docs/pixels.md)."""
    b, c, h, w = maps.shape
    weights = torch.softmax(maps.reshape(b, c, h * w) / temperature, dim=-1).reshape(b, c, h, w)
    rows = torch.linspace(-1.0, 1.0, h, device=maps.device)
    cols = torch.linspace(-1.0, 1.0, w, device=maps.device)
    return torch.cat([(weights.sum(3) * rows).sum(2), (weights.sum(2) * cols).sum(2)], dim=1)


# the buffers that standardise a classifier's inputs, its images' first
NORMALIZATIONS = ("input_mean", "input_scale", "proprio_mean", "proprio_scale", "keypoint_mean", "keypoint_scale",
                  "keypoint_basis", "background", "change_scale")
IMAGE_CHUNK = 1024  # images made float at once by the first convolution: 170 MB of 84 x 84 x 6


class _ImageConvolution(torch.autograd.Function):
    """The first convolution of uint8 images ``(B, H, W, C)``, as ``F.conv2d`` of their
    float copy but without keeping that copy for the backward pass: the images are kept
    as they came (a quarter of the memory) and made float again, ``IMAGE_CHUNK`` at a
    time, for the weights' gradient. On Can's batches of 10,000 distinct 84 x 84 x 6
    images the float copy alone is 1.7 GB."""

    @staticmethod
    def forward(ctx, images, weight, bias, stride: int, groups: int):
        ctx.save_for_backward(images, weight)
        ctx.stride, ctx.groups = stride, groups
        return torch.cat([F.conv2d(_as_float(part), weight, bias, stride=stride, groups=groups)
                          for part in images.split(IMAGE_CHUNK)])

    @staticmethod
    def backward(ctx, grad):
        images, weight = ctx.saved_tensors
        grad_weight = torch.zeros_like(weight)
        for part, part_grad in zip(images.split(IMAGE_CHUNK), grad.split(IMAGE_CHUNK)):
            grad_weight += torch.nn.grad.conv2d_weight(_as_float(part), weight.shape, part_grad, stride=ctx.stride,
                                                       groups=ctx.groups)
        return None, grad_weight, grad.sum((0, 2, 3)), None, None


def _as_float(images: torch.Tensor) -> torch.Tensor:
    """``(B, H, W, C) uint8`` -> ``(B, C, H, W) float32``."""
    return images.permute(0, 3, 1, 2).float()


class ImageModeClassifier(nn.Module):
    def __init__(self, config: ImageClassifierConfig, seed: int = 0):
        super().__init__()
        self.config = config
        channels, layers, views = input_channels(config), [], config.views
        with torch.random.fork_rng(devices=[]):  # the encoder's initialisation, from the seed, leaving torch's own stream
            torch.manual_seed(seed)
            for i, width in enumerate(config.channels):
                if i == 0:
                    layers.append(nn.Conv2d(channels, width * views, config.patch, stride=config.patch, groups=views))
                else:
                    layers += [nn.ReLU(), nn.Conv2d(channels, width * views, 3, padding=1, groups=views)]
                channels = width * views
        self.encoder = nn.Sequential(*layers)
        sizes = ((config.components or 2 * channels) + config.proprio, *config.hidden, config.num_modes)
        self.weights, self.biases = batched_layers(sizes, config.heads, seed)
        self.register_buffer("input_mean", torch.zeros(*config.image_shape[:2], input_channels(config)))
        self.register_buffer("input_scale", torch.ones(()))
        self.register_buffer("proprio_mean", torch.zeros(config.proprio))
        self.register_buffer("proprio_scale", torch.ones(config.proprio))
        self.register_buffer("keypoint_mean", torch.zeros(2 * channels))
        self.register_buffer("keypoint_scale", torch.ones(2 * channels))
        self.register_buffer("keypoint_basis", torch.zeros(2 * channels, config.components))
        self.register_buffer("background", torch.zeros(config.image_shape))
        self.register_buffer("change_scale", torch.ones(*config.image_shape[:2], views))

    @property
    def device(self) -> torch.device:
        return self.weights[0].device

    def shared_parameters(self) -> list[nn.Parameter]:
        """The encoder's: every hypothesis's, with no dimension of hypotheses (kept whole when one is kept)."""
        return list(self.encoder.parameters())

    def set_normalization(self, images: np.ndarray, proprio: np.ndarray | None = None,
                          chunks: Iterable[torch.Tensor] | None = None) -> None:
        """Standardise inputs by the mean image of ``images: (M, H, W, C) uint8`` and their
        spread about it, and ``proprio: (M, P)`` by each column's mean and deviation. With
        ``config.background``, first fit the still scene: its background on ``images`` and
        each pixel's largest change on every training image, ``chunks`` of ``(B, H, W, C)
        uint8`` (``images`` where None)."""
        if self.config.background:
            self.background.copy_(torch.as_tensor(images).float().median(0).values)
            self.change_scale.copy_(self._largest_change([torch.as_tensor(images)] if chunks is None else chunks))
            images = self.change_images(torch.as_tensor(images))
        images = torch.as_tensor(images).float()
        mean = images.mean(0)
        self.input_mean.copy_(mean)
        self.input_scale.copy_((images - mean).std().clamp_min(1e-3))
        if self.config.proprio:
            proprio = torch.as_tensor(proprio).float()
            self.proprio_mean.copy_(proprio.mean(0))
            self.proprio_scale.copy_(proprio.std(0).clamp_min(1e-6))

    def _largest_change(self, chunks: Iterable[torch.Tensor]) -> torch.Tensor:
        """``(H, W, views)`` each pixel's largest change from the background over the images
        of ``chunks``; where it is under a tenth of the view's median pixel's, that median (a
        pixel nothing moved over in training, which should not be amplified)."""
        largest = torch.zeros_like(self.change_scale)
        for images in chunks:
            largest = torch.maximum(largest, self._change(images.to(largest.device)).amax(0))
        typical = largest.flatten(0, 1).median(0).values.clamp_min(1.0)
        return torch.where(largest < 0.1 * typical, typical, largest)

    def _change(self, images: torch.Tensor) -> torch.Tensor:
        """``images: (B, H, W, C) uint8`` -> ``(B, H, W, views)`` each view's distance in colour
        from the background, per pixel."""
        difference = images.float() - self.background
        return difference.reshape(*difference.shape[:-1], self.config.views, -1).norm(dim=-1)

    def change_images(self, images: torch.Tensor) -> torch.Tensor:
        """``images: (B, H, W, C) uint8`` -> ``(B, H, W, views)`` float: each pixel's change from
        the still scene's background as a share of the largest change it showed in training,
        about 1 wherever a moving object covers it, whatever the colour behind.

        Why: the plain standardised image shows the end effector by its contrast with what
        is under it. On the 2D table that contrast differs 2.6 times between the modes'
        colours, so a marker half over a boundary pulls its keypoints toward the side of
        higher contrast, and their error in locating it doubles near polygon edges
        (docs/pixels.md)."""
        return self._change(images) / self.change_scale

    def standardised(self, images: torch.Tensor) -> torch.Tensor:
        """``images: (B, H, W, C) uint8`` -> ``(B, C', H, W)`` float, what the encoder reads:
        the image (or its change, ``config.background``) less the mean, over the spread."""
        x = self.change_images(images) if self.config.background else images.float()
        return ((x - self.input_mean) / self.input_scale).permute(0, 3, 1, 2)

    def features(self, images: torch.Tensor) -> torch.Tensor:
        """``images: (B, H, W, C) uint8`` -> ``(B, 2 * keypoints)``.

        The colour image's standardisation is folded into the first (linear) convolution,
        ``conv((x - m) / s) = conv_{W/s}(x) - conv_{W/s}(m)``, which spares an elementwise
        pass over every image (a third of the training time, measured)."""
        if self.config.background:
            return spatial_softmax(self.encoder(self.standardised(images)))
        first = self.encoder[0]
        weight, groups = first.weight / self.input_scale, self.config.views
        offset = F.conv2d(self.input_mean.permute(2, 0, 1)[None], weight, stride=first.stride, groups=groups)
        x = _ImageConvolution.apply(images, weight, first.bias, first.stride[0], groups)
        return spatial_softmax(self.encoder[1:](x - offset))

    def set_keypoint_normalization(self, keypoints: torch.Tensor) -> None:
        """Standardise the keypoints the heads see by each one's mean and deviation over
        ``keypoints: (M, 2 * keypoints)``, as a frozen encoder's are
        (:mod:`~modeground.grounding.keypoints`); with ``config.components`` C, project them
        on their top C principal components there, each scaled to unit variance.

        Why: a frozen encoder's keypoints of one moving object are near copies of its
        position (on the 2D task, the first 2 components hold 99.3-99.5 % of the variance),
        and the heads' training breaks down on copies of one position (docs/pixels.md)."""
        self.keypoint_mean.copy_(keypoints.mean(0))
        self.keypoint_scale.copy_(keypoints.std(0).clamp_min(1e-3))
        if self.config.components:
            centred = (keypoints - self.keypoint_mean) / self.keypoint_scale
            _, singular, directions = torch.linalg.svd(centred, full_matrices=False)
            spread = (singular[:self.config.components] / max(len(keypoints) - 1, 1) ** 0.5).clamp_min(1e-6)
            self.keypoint_basis.copy_(directions[:self.config.components].T / spread)

    def forward(self, images: torch.Tensor, proprio: torch.Tensor | None = None) -> torch.Tensor:
        lead = images.shape[:-3]
        x = self.heads(self.features(images.reshape(-1, *images.shape[-3:])), proprio)
        return x.reshape(self.config.heads, *lead, self.config.num_modes)

    def heads(self, keypoints: torch.Tensor, proprio: torch.Tensor | None = None) -> torch.Tensor:
        """``keypoints: (B, 2 * keypoints)`` the encoder's, ``proprio: (B, P)`` -> logits ``(heads, B, K)``."""
        features = (keypoints - self.keypoint_mean) / self.keypoint_scale
        if self.config.components:
            features = features @ self.keypoint_basis
        if self.config.proprio:
            if proprio is None:
                raise ValueError(f"this classifier reads {self.config.proprio} proprioceptive inputs beside the images")
            proprio = (proprio.reshape(-1, self.config.proprio) - self.proprio_mean) / self.proprio_scale
            features = torch.cat([features, proprio], dim=1)
        return batched_forward(features[None].expand(self.config.heads, -1, -1), self.weights, self.biases)

    def beliefs(self, images: torch.Tensor, proprio: torch.Tensor | None = None) -> torch.Tensor:
        return torch.softmax(self.forward(images, proprio), dim=-1)

    def keep_head(self, head: int) -> ImageModeClassifier:
        """A one-hypothesis classifier: the shared encoder and head ``head``."""
        single = type(self)(ImageClassifierConfig(**{**asdict(self.config), "heads": 1}))
        with torch.no_grad():
            single.encoder.load_state_dict(self.encoder.state_dict())
            for name in NORMALIZATIONS:
                getattr(single, name).copy_(getattr(self, name))
            for dst, src in zip([*single.weights, *single.biases], [*self.weights, *self.biases]):
                dst.copy_(src[head:head + 1])
        return single.to(self.device)

    @torch.no_grad()
    def predict(self, images: np.ndarray, proprio: np.ndarray | None = None, head: int = 0,
                batch: int = 4096) -> np.ndarray:
        """``images: (..., H, W, C) uint8``, ``proprio: (..., P)`` -> ``(...) int64`` most likely mode under ``head``."""
        images = np.asarray(images, dtype=np.uint8)
        flat = images.reshape(-1, *images.shape[-3:])
        extra = None if proprio is None else np.asarray(proprio, np.float32).reshape(len(flat), -1)
        out = []
        for i in range(0, len(flat), batch):
            part = None if extra is None else torch.from_numpy(extra[i:i + batch]).to(self.device)
            out.append(self.forward(torch.from_numpy(flat[i:i + batch]).to(self.device), part)[head].argmax(-1).cpu())
        return torch.cat(out).numpy().reshape(images.shape[:-3])

    # --- checkpoints -------------------------------------------------------------------

    def save(self, directory: str | Path) -> None:
        save_checkpoint(self, directory, "cnn")

    @classmethod
    def load(cls, directory: str | Path) -> ImageModeClassifier:
        raw, tensors = read_checkpoint(directory)
        model = cls(ImageClassifierConfig(**{**raw, **{k: tuple(raw[k]) for k in ("image_shape", "hidden", "channels")}}))
        model.load_state_dict(model.completed(tensors))
        return model

    def completed(self, tensors: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """``tensors``, a saved state of this model, with the standardisation buffers that
        states written before them lack at this model's defaults: the proprioception's (0.5.0
        read images alone), the keypoints' (0.17.0), their basis (0.20.0) and the still
        scene's (0.21.0)."""
        return {**{name: getattr(self, name) for name in NORMALIZATIONS[2:]}, **tensors}
