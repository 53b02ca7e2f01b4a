"""What F_T's heatmaps say, as numbers the choosers and stopping rules read: how much of a
map sits at its peak (one block or several?), where its candidates lie, and F_T's maps of
the command extended by each question's words, all in one batch.

Introduced in lesson 07 (``notebooks/07_beyond_the_paper.ipynb``).
"""
from __future__ import annotations

import numpy as np
import torch

from .. import data as D
from .. import heatmaps
from ..language import tokenize
from ..vocabulary import PAPER, Vocabulary

#: Words of a command that say where the block is (besides the vocabulary's own).
POSITION_WORDS = {"upper", "lower", "left", "right", "middle", "top", "bottom", "leftmost",
                  "rightmost", "center", "centre"}
#: Position questions along each direction between two blocks (degrees; image rows grow
#: downwards, so 45 runs from upper left to lower right).
AXES = {0: ("left", "right"), 45: ("upperleft", "lowerright"), 90: ("upper", "lower"),
        135: ("upperright", "lowerleft")}
MIN_SEPARATION = 35.0  #: px between two candidate blocks' centres (a block is ~30 px wide)

_C = heatmaps.cell_centres()
_CELLS = torch.tensor(np.stack(np.meshgrid(_C, _C, indexing="ij"), -1).reshape(-1, 2))  # (row, col) px


_CT = torch.tensor(_C, dtype=torch.float64)


def near_peak(heat: torch.Tensor) -> torch.Tensor:
    """(N, 64, 64) maps -> (N, 4096) bool: cells within the success radius (20 px at 256 px)
    of each map's argmax (distances between cell centres, row and column apart)."""
    n = len(_CT)
    top = heat.flatten(1).argmax(1)
    dy = _CT[top // n][:, None, None] - _CT[None, :, None]     # (N, 64, 1)
    dx = _CT[top % n][:, None, None] - _CT[None, None, :]      # (N, 1, 64)
    dist = torch.sqrt(dy * dy + dx * dx).flatten(1)
    return dist * 256 / D.IMAGE_SIZE < heatmaps.SUCCESS_PX_256


def as_mass(heat: torch.Tensor) -> torch.Tensor:
    """Heatmaps clamped at 0 and normalised to sum 1 (a flat map becomes uniform)."""
    m = heat.flatten(1).clamp_min(0).double()
    s = m.sum(1, keepdim=True)
    return torch.where(s > 0, m / s.clamp_min(1e-12), torch.full_like(m, 1 / m.shape[1]))


def _share(heat: torch.Tensor) -> torch.Tensor:
    heat = heat.reshape(-1, *heat.shape[-2:])
    return (as_mass(heat) * near_peak(heat)).sum(1).float()


_IDEAL = float(_share(torch.from_numpy(heatmaps.gaussian_heatmap(125.0, 125.0)))[0])


def peak_share(heat: torch.Tensor) -> torch.Tensor:
    """Share of each map's positive mass within 20 px of its argmax, over the share an
    ideal one-block map (the training target, eq. 2) holds: about 1 for one block, 0.5 for
    two equal blocks. Our uncertainty of a map is U = 1 - peak_share."""
    return _share(heat) / _IDEAL


def command_kinds(command: str, vocabulary: Vocabulary = PAPER) -> dict[str, bool]:
    """Does ``command`` name a colour / a position? ``{"colour": ..., "position": ...}``."""
    words = set(tokenize(command))
    positions = POSITION_WORDS | {w for q in vocabulary.positions for w in vocabulary.words(q)}
    return {"colour": bool(words & set(vocabulary.colours)), "position": bool(words & positions)}


def question_labels(vocabulary: Vocabulary = PAPER) -> list[str]:
    """The questions that add words to the command (all but "This one?")."""
    return [q for q in vocabulary.labels if q != "this"]


#: The paper's 14 questions that add words, in order.
LABELS = question_labels(PAPER)


def augmented_commands(command: str, vocabulary: Vocabulary = PAPER) -> list[str]:
    """The command, then the command with each question's words appended (vocabulary order,
    "This one?" left out)."""
    return [command] + [" ".join([command.strip(), *vocabulary.words(q)])
                        for q in question_labels(vocabulary)]


def canonical_commands(vocabulary: Vocabulary = PAPER) -> list[str]:
    """The command F_T reads to find "the q block" for each question: "pick up the upper
    right block", "pick up the red block", ..."""
    return [f"pick up the {' '.join(vocabulary.words(q))} block" for q in question_labels(vocabulary)]


@torch.no_grad()
def augmented_heatmaps(t2p, feats, bank, commands: list[str]) -> torch.Tensor:
    """F_T's heatmaps (N, 64, 64) for all ``commands`` on one encoded image: one batched
    pass, dropout off (the M_p of eqs. 3-5 with no sampling)."""
    t2p.eval()
    w, n = bank.batch(commands)
    return t2p.decode(feats, t2p.encoder(w, n))


def candidate_axis(m_p) -> tuple[str, str]:
    """The pair of position labels along the direction between M_p's two strongest
    candidates: its argmax and its highest cell MIN_SEPARATION px or more away."""
    m = torch.as_tensor(m_p).float().flatten().clamp_min(0)
    a = _CELLS[m.argmax()]
    far = torch.cdist(a[None, None].double(), _CELLS[None].double())[0, 0] >= MIN_SEPARATION
    b = _CELLS[torch.where(far, m, torch.full_like(m, -1)).argmax()]
    (dy, dx) = (b - a).tolist()
    angle = np.degrees(np.arctan2(dy, dx)) % 180
    return AXES[min(AXES, key=lambda d: min(abs(angle - d), 180 - abs(angle - d)))]
