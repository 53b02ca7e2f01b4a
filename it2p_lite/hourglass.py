"""Text2Pickup F_T (Sec. III-A, Fig. 2): an hourglass network whose top-down path is
told the command. Residual modules, max-pool down, nearest-neighbour up, a skip branch at
every scale; before each upsampling the LSTM state h is mapped to an H x W map and
concatenated to the features (and, our addition, scales and shifts them: FiLM).

Introduced in lesson 03 (``notebooks/03_text2pickup.ipynb``).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .lstm import LSTMEncoder


@dataclass(frozen=True)
class ModelConfig:
    """Sizes of F_T. ``LITE`` trains on a laptop CPU; ``PAPER`` is Sec. III-C's network."""
    input_size: int = 64      #: image side fed to the network (n_i)
    heatmap_size: int = 64    #: output heatmap side (n_m)
    channels: int = 32        #: features in each residual module
    depth: int = 4            #: number of pool / upsample steps
    lstm_hidden: int = 256    #: size of h
    dropout: float = 0.1      #: d_r, used for training and for MC sampling
    film: bool = True         #: also modulate features with h (beyond the paper)

    def to_dict(self):
        return asdict(self)


LITE = ModelConfig()
PAPER = ModelConfig(input_size=256, channels=256, depth=4, film=False)
CONFIGS = {"lite": LITE, "paper": PAPER}


class Residual(nn.Module):
    """Pre-activation residual module: two 3x3 convolutions and a skip (1x1 if needed)."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.bn1, self.conv1 = nn.BatchNorm2d(cin), nn.Conv2d(cin, cout, 3, padding=1, bias=False)
        self.bn2, self.conv2 = nn.BatchNorm2d(cout), nn.Conv2d(cout, cout, 3, padding=1, bias=False)
        self.skip = nn.Identity() if cin == cout else nn.Conv2d(cin, cout, 1, bias=False)

    def forward(self, x):
        y = self.conv1(F.relu(self.bn1(x), inplace=True))
        y = self.conv2(F.relu(self.bn2(y), inplace=True))
        return y + self.skip(x)


def upsample2x(x: torch.Tensor) -> torch.Tensor:
    """Nearest-neighbour 2x upsampling, as ``F.interpolate(x, scale_factor=2)``."""
    n, c, h, w = x.shape
    if x.is_contiguous(memory_format=torch.channels_last) and not x.is_contiguous():
        y = x.permute(0, 2, 3, 1)[:, :, None, :, None, :].expand(n, h, 2, w, 2, c)
        return y.reshape(n, 2 * h, 2 * w, c).permute(0, 3, 1, 2)  # stays channels-last
    return x[:, :, :, None, :, None].expand(n, c, h, 2, w, 2).reshape(n, c, 2 * h, 2 * w)


class Text2Pickup(nn.Module):
    """F_T(I, C) -> position heatmap logits (N, n_m, n_m).

    The image half (``encode_image``) depends neither on the command nor on dropout, so it
    runs once per image; ``decode`` runs once per command, or per MC sample."""

    def __init__(self, config: ModelConfig = LITE):
        super().__init__()
        self.config = cfg = config
        c = cfg.channels
        stem = [nn.Conv2d(3, c, 3, padding=1)]
        size = cfg.input_size
        while size > cfg.heatmap_size:  # the paper's 256 px input: stride down to 64
            stem += [nn.ReLU(), nn.Conv2d(c, c, 3, stride=2, padding=1)]
            size //= 2
        self.stem = nn.Sequential(*stem, Residual(c, c))
        self.skips = nn.ModuleList(Residual(c, c) for _ in range(cfg.depth))
        self.downs = nn.ModuleList(Residual(c, c) for _ in range(cfg.depth))
        self.bottom = Residual(c, c)
        # per upsampling step d (resolution heatmap_size / 2^(d+1)): a map of h and a fuser
        self.map_sizes = [cfg.heatmap_size >> (d + 1) for d in range(cfg.depth)]
        self.text_maps = nn.ModuleList(nn.Linear(cfg.lstm_hidden, s * s) for s in self.map_sizes)
        self.films = (nn.ModuleList(nn.Linear(cfg.lstm_hidden, 2 * c) for _ in self.map_sizes)
                      if cfg.film else None)
        self.fuse = nn.ModuleList(Residual(c + 1, c) for _ in self.map_sizes)
        # the command-dependent head runs at half resolution; the finest skip branch
        # enters through a linear 1x1 map computed once per image
        self.head = nn.Sequential(nn.BatchNorm2d(c), nn.ReLU(), nn.Conv2d(c, c, 1), nn.ReLU(),
                                  nn.Conv2d(c, 1, 1))
        self.fine = nn.Sequential(nn.BatchNorm2d(c), nn.ReLU(), nn.Conv2d(c, 1, 1))
        self.encoder = LSTMEncoder(50, cfg.lstm_hidden)

    def encode_image(self, images: torch.Tensor) -> list[torch.Tensor]:
        """Bottom-up path: images (B, 3, n_i, n_i) in [0, 1] -> [fine map, skip_1, ...,
        skip_{depth-1}, bottom features]."""
        x = self.stem(images)
        feats = []
        for skip, down in zip(self.skips, self.downs):
            feats.append(skip(x))
            x = down(F.max_pool2d(x, 2))
        feats.append(self.bottom(x))
        feats[0] = self.fine(feats[0])
        return feats

    def decode(self, feats, h, index=None, mc: bool = False, masks=None) -> torch.Tensor:
        """Top-down path: heatmap logits (N, n_m, n_m) for commands h (N, hidden) on the
        images ``index`` (N,) of ``feats`` (or on its single image, when ``index`` is None).

        Channel dropout (rate d_r) is on in training and when ``mc`` is set (eqs. 3-5).
        ``masks``: instead, the dropout masks to apply, one (N, C, 1, 1) per upsampling step,
        deepest first (``uncertainty.dropout_masks``; a row of ones is a pass without dropout)."""
        if index is not None:
            feats = [f[index] for f in feats]
        drop = self.training or mc
        n = h.shape[0]
        x = feats[-1].expand(n, -1, -1, -1)
        for j, d in enumerate(reversed(range(self.config.depth))):
            if masks is not None:
                x = x * masks[j]
            else:
                x = F.dropout2d(x, self.config.dropout, training=drop)
            s = self.map_sizes[d]
            if self.films is not None:
                g, b = self.films[d](h).chunk(2, dim=-1)
                x = x * (1 + g[:, :, None, None]) + b[:, :, None, None]
            x = self.fuse[d](torch.cat([x, self.text_maps[d](h).view(n, 1, s, s)], dim=1))
            if d > 0:
                x = upsample2x(x) + feats[d]
        return (upsample2x(self.head(x)) + feats[0])[:, 0]

    def forward(self, images, words, lengths, index=None, mc: bool = False):
        return self.decode(self.encode_image(images), self.encoder(words, lengths), index, mc)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


#: The lowest and highest mean brightness (0-255) of the 455 training images: F_T saw one lab's
#: lighting (``tests/test_language_and_nets.py`` reads it again from the dataset).
TRAINING_BRIGHTNESS = (30.5, 45.4)


def within_training_lighting(image: np.ndarray) -> np.ndarray:
    """A uint8 RGB image whose mean brightness is outside TRAINING_BRIGHTNESS, scaled to the
    nearest end of it (past the paper: a darker or brighter room); any other comes back as
    it is, so every image of the dataset reaches F_T unchanged."""
    image = np.asarray(image)
    mean = float(image.mean()) if image.size else 0.0
    lo, hi = TRAINING_BRIGHTNESS
    if lo <= mean <= hi or mean <= 0:
        return image
    scaled = image.astype(np.float32) * ((lo if mean < lo else hi) / mean)
    return np.clip(np.rint(scaled), 0, 255).astype(np.uint8)


def images_to_tensor(images, size: int) -> torch.Tensor:
    """uint8 RGB images (B, H, W, 3) or a list of them -> float tensor (B, 3, size, size),
    each first brought into the training images' lighting (``within_training_lighting``)."""
    import cv2
    out = np.stack([cv2.resize(within_training_lighting(im), (size, size), interpolation=cv2.INTER_AREA)
                    for im in images]).astype(np.float32) / 255.0
    return torch.from_numpy(out).permute(0, 3, 1, 2).contiguous()