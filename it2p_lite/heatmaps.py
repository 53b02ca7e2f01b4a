"""The task in numbers: a target as a Gaussian heatmap (what F_T is trained to draw, eq. 2),
a heatmap back to the pixel it points at, and the paper's success rule (within 20 px at
256 px).

Introduced in lesson 00 (``notebooks/00_task_and_data.ipynb``).
"""
from __future__ import annotations

import numpy as np

from .data import IMAGE_SIZE

HEATMAP_SIZE = 64  #: side of the paper's heatmaps (n_m)
GT_VARIANCE = 500.0  #: upstream's Gaussian covariance, px^2 at 250 px
SUCCESS_PX_256 = 20.0  #: the paper's success radius at 256 px
SUCCESS_PX = SUCCESS_PX_256 * IMAGE_SIZE / 256  #: the same radius at 250 px (19.53 px)


def cell_centres(size: int = HEATMAP_SIZE, image_size: int = IMAGE_SIZE) -> np.ndarray:
    """Pixel coordinate (image_size px) of the centre of each of a heatmap's ``size`` cells."""
    return (np.arange(size) + 0.5) * image_size / size - 0.5


def gaussian_heatmap(x, y, size: int = HEATMAP_SIZE, image_size: int = IMAGE_SIZE,
                     variance: float = GT_VARIANCE) -> np.ndarray:
    """Ground-truth position heatmap M_p^gt in the loss of eq. (2): an isotropic Gaussian centred on
    (x, y) with ``variance`` px^2 in the image, peak 1, sampled at the centres of a
    ``size`` x ``size`` grid (what resizing the full-size map gives, to < 1e-3)."""
    scalar = np.ndim(x) == 0
    x = np.atleast_1d(np.asarray(x, dtype=np.float64))
    y = np.atleast_1d(np.asarray(y, dtype=np.float64))
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"gaussian_heatmap: x and y must be two numbers or two 1-D arrays of "
                         f"one length, got shapes {x.shape} and {y.shape}")
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise ValueError("gaussian_heatmap: the centre (x, y) holds NaN or infinite values")
    c = cell_centres(size, image_size)
    gx = np.exp(-(c[None, :] - x[:, None]) ** 2 / (2 * variance))
    gy = np.exp(-(c[None, :] - y[:, None]) ** 2 / (2 * variance))
    maps = (gy[:, :, None] * gx[:, None, :]).astype(np.float32)
    return maps[0] if scalar else maps


def heatmap_argmax(heatmap, image_size=(IMAGE_SIZE, IMAGE_SIZE)) -> tuple[float, float]:
    """Pixel (x column, y row) in an image of ``image_size`` = (width, height) that the
    heatmap's highest cell maps back to (centre of the cell; kept inside an image smaller
    than the heatmap)."""
    h = np.asarray(heatmap)
    if h.ndim != 2 or h.size == 0:
        raise ValueError(f"heatmap_argmax: expected a 2-D heatmap, got shape {h.shape}")
    if not np.isfinite(h).all():
        raise ValueError("heatmap_argmax: the heatmap holds NaN or infinite values")
    r, c = np.unravel_index(int(np.argmax(h)), h.shape)
    w, hh = image_size
    x, y = (c + 0.5) * w / h.shape[1] - 0.5, (r + 0.5) * hh / h.shape[0] - 0.5
    return min(max(x, 0.0), w - 1.0), min(max(y, 0.0), hh - 1.0)


def is_success(px, py, x, y) -> bool:
    """The paper's rule: within 20 px of the target at 256 px image size."""
    return float(np.hypot(px - x, py - y)) * 256 / IMAGE_SIZE < SUCCESS_PX_256
