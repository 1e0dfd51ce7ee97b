"""An image classifier's encoder pretrained as a keypoint autoencoder, then frozen.

Trained end to end by the GLiDE losses alone, the CNN's hypotheses learn where the end
effector is long after a state classifier on the same replays has found the modes, and
several runs collapse (docs/pixels.md). The losses' sparse labels are a poor teacher of
*where* things are; the images themselves are a good one. So the encoder is first
trained, with no labels, to reconstruct each image from its keypoints alone: every
keypoint becomes a Gaussian blob on the encoder's map grid, and a small convolutional
decoder must redraw the image (less its mean) from those blobs (KeyNet, Jakab et al.
2018; the spatial autoencoders of Finn et al. 2016). What moves in the images, the end
effector, is all the blobs can explain, so the keypoints come to follow it. The encoder
is then frozen, its keypoints standardised like states, and the GLiDE losses train the
heads on them, at about a state classifier's cost once the keypoints are computed.

``pretrain_keypoints(model, table, config)`` trains ``model``'s encoder in place;
``table[rows: (B,) int64] -> (images (B, H, W, C) uint8, proprio)`` gives the images.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn
from torch.nn import functional as F

from modeground.grounding.vision import ImageModeClassifier, input_channels


@dataclass(frozen=True)
class KeypointPretraining:
    """``updates`` Adam steps on batches of ``batch`` distinct training images at ``lr``;
    ``sigma``: a keypoint's blob's standard deviation in image units ([-1, 1] across);
    ``width``: the decoder's channels. Why 3000 updates (one to two minutes of 64 x 64 images
    on 2 CPU cores): on the 5-mode development seed 10, the keypoints of 1500 gave a GLiDE mIoU
    of 0.717 and those of 3000 0.811; an MLP on the true modes gave 0.896 and 0.921, against
    0.960 on the (x, y) state. A sigma of 0.05 or 0.2, or a learning rate of 3e-3, did no better
    (docs/pixels.md)."""

    updates: int = 3000
    batch: int = 64
    lr: float = 1e-3
    sigma: float = 0.1
    width: int = 32


class KeypointDecoder(nn.Module):
    """``blobs: (B, K, h, w)`` -> ``(B, C, 2h, 2w)``, the image at twice the resolution of
    the encoder's maps."""

    def __init__(self, keypoints: int, channels: int, width: int):
        super().__init__()
        self.layers = nn.Sequential(
            nn.Conv2d(keypoints, width, 3, padding=1), nn.ReLU(),
            nn.Conv2d(width, width, 3, padding=1), nn.ReLU(),
            nn.Upsample(scale_factor=2, mode="nearest"),
            nn.Conv2d(width, channels, 3, padding=1))

    def forward(self, blobs: torch.Tensor) -> torch.Tensor:
        return self.layers(blobs)


def keypoint_blobs(keypoints: torch.Tensor, size: tuple[int, int], sigma: float) -> torch.Tensor:
    """``keypoints: (B, 2K)`` (K rows, then K columns, in [-1, 1], as the spatial softmax
    gives them) -> ``(B, K, h, w)`` a Gaussian of ``sigma`` at each."""
    k = keypoints.shape[1] // 2
    rows = torch.linspace(-1.0, 1.0, size[0], device=keypoints.device)
    cols = torch.linspace(-1.0, 1.0, size[1], device=keypoints.device)
    dr = (rows[None, None, :] - keypoints[:, :k, None]) ** 2  # (B, K, h)
    dc = (cols[None, None, :] - keypoints[:, k:, None]) ** 2  # (B, K, w)
    return torch.exp(-(dr[..., :, None] + dc[..., None, :]) / (2 * sigma ** 2))


def reconstruction_target(model: ImageModeClassifier, images: torch.Tensor) -> torch.Tensor:
    """``images: (B, H, W, C) uint8`` -> ``(B, C', 2h, 2w)`` at twice the encoder's map size
    (h, w), standardised as the encoder sees them (``model.standardised``) and averaged
    over the pixels of each target cell."""
    return F.avg_pool2d(model.standardised(images), model.config.patch // 2)


def pretrain_keypoints(model: ImageModeClassifier, table, config: KeypointPretraining, seed: int) -> list[float]:
    """Trains ``model``'s encoder to reconstruct ``table``'s images from its keypoints;
    returns the reconstruction loss (mean squared error) of every 100th update."""
    image_shape = model.config.image_shape
    map_size = (image_shape[0] // model.config.patch, image_shape[1] // model.config.patch)
    keypoints = model.config.channels[-1] * model.config.views
    generator = torch.Generator().manual_seed(seed)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        decoder = KeypointDecoder(keypoints, input_channels(model.config), config.width).to(model.device)
    encoder = list(model.encoder.parameters())
    optimizer = torch.optim.Adam([*encoder, *decoder.parameters()], lr=config.lr)
    losses = []
    for update in range(config.updates):
        rows = torch.randint(len(table), (config.batch,), generator=generator)
        images, _ = table[rows]
        blobs = keypoint_blobs(model.features(images), map_size, config.sigma)
        loss = F.mse_loss(decoder(blobs), reconstruction_target(model, images))
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        if update % 100 == 0 or update == config.updates - 1:
            losses.append(loss.item())
    return losses
