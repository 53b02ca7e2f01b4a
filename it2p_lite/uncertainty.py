"""MC-dropout heatmaps (eqs. 3-5): T stochastic passes of F_T give the position heatmap
M_p (their mean) and the uncertainty heatmap M_u (their standard deviation); the UCB map
of eq. (6) is M_c = M_p + beta * M_u.

Introduced in lesson 04 (``notebooks/04_uncertainty.ipynb``).
"""
from __future__ import annotations

import numpy as np
import torch

T_SAMPLES = 100  #: the paper's T
MAX_SAMPLES = 1000  #: the most T allowed: one batch of T passes (T = 1000: ~1.4 GB)
BETA = 2.0       #: the paper's beta in eq. (6)


def mean_and_std(samples: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Eqs. (3)-(5) over the first axis: M_p = mean, M_u = sqrt(E[M^2] - M_p^2)."""
    m_p = samples.mean(dim=0)
    var = (samples * samples).mean(dim=0) - m_p * m_p
    return m_p, var.clamp_min(0).sqrt()


@torch.no_grad()
def mc_dropout_heatmaps(model, image: torch.Tensor, words: torch.Tensor, lengths: torch.Tensor,
                        samples: int = T_SAMPLES, seed: int | None = None):
    """M_p, M_u (each (n_m, n_m)) for one image (1, 3, n_i, n_i) and one command.

    The bottom-up path and the LSTM do not depend on the dropout mask: they run once, and
    only the top-down path runs ``samples`` times, as one batch. With ``seed`` the masks
    are drawn from that seed (torch's global generator is left as it was)."""
    if not 1 <= samples <= MAX_SAMPLES:
        raise ValueError(f"samples must be between 1 and {MAX_SAMPLES}, got {samples}")
    model.eval()
    feats = model.encode_image(image)
    h = model.encoder(words, lengths)
    if h.shape[0] != 1:
        raise ValueError("mc_dropout_heatmaps takes one command at a time")
    with torch.random.fork_rng(devices=[], enabled=seed is not None):
        if seed is not None:
            torch.manual_seed(seed)
        heat = model.decode(feats, h.expand(samples, -1), mc=True)
    return mean_and_std(heat)


def dropout_masks(model, samples: int = T_SAMPLES, seed: int = 0) -> list[torch.Tensor]:
    """The channel-dropout masks of ``mc_dropout_heatmaps(..., samples, seed)``: one
    (samples, C, 1, 1) tensor per upsampling step of ``model.decode``, deepest first, 0 or
    1 / (1 - d_r), drawn as ``F.dropout2d`` draws them (so ``decode(..., masks=...)`` gives
    the same T samples of eq. 3). torch's global generator is left as it was."""
    if not 1 <= samples <= MAX_SAMPLES:
        raise ValueError(f"samples must be between 1 and {MAX_SAMPLES}, got {samples}")
    keep = 1 - model.config.dropout
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return [torch.empty(samples, model.config.channels, 1, 1).bernoulli_(keep).div_(keep)
                for _ in range(model.config.depth)]


def ucb_map(m_p: torch.Tensor, m_u: torch.Tensor, beta: float = BETA) -> torch.Tensor:
    """Eq. (6): M_c = M_p + beta * M_u (tensors or arrays of one shape, finite)."""
    if tuple(m_p.shape) != tuple(m_u.shape):
        raise ValueError(f"ucb_map: M_p has shape {tuple(m_p.shape)} but M_u {tuple(m_u.shape)}")
    finite = torch.isfinite if isinstance(m_p, torch.Tensor) else np.isfinite
    if not (bool(finite(m_p).all()) and bool(finite(m_u).all())):
        raise ValueError("ucb_map: M_p or M_u holds NaN or infinite values")
    return m_p + beta * m_u
