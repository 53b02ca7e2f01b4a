"""The maps and features that F_Q's and the grounded chooser's training and ask-or-act's
calibration read, computed once from F_T and kept in the disk cache (``cache``): M_p and M_u
(float16, T = 100 MC-dropout samples) of many (image, command) pairs, and the grounded
chooser's features of the same pairs. An entry is keyed by the image file's digest and the
command; a file by F_T's digest, the sampling settings and the vocabulary.

Introduced in lesson 05 (``notebooks/05_questions.ipynb``).
"""
from __future__ import annotations

import hashlib

import torch
from tqdm import tqdm

from ..infra import cache
from .. import data as D
from ..hourglass import images_to_tensor
from ..interaction.grounded import question_features
from ..interaction.maps import augmented_commands, augmented_heatmaps, canonical_commands
from ..language import CommandBank
from ..uncertainty import mc_dropout_heatmaps
from ..vocabulary import PAPER, Vocabulary


def _image_digests(ds: D.Dataset, ids) -> dict[int, str]:
    return {i: hashlib.sha1(ds.image_path(i).read_bytes()).hexdigest() for i in sorted(set(ids))}


def _cached(kind: str, depends_on, ds, keys, names, compute, use_file: bool) -> dict:
    """{(image, command): value} for ``keys``: from the cache file, the rest ``compute``d
    (``compute(todo) -> {(image, command): value}``) and added to the file."""
    keys = sorted(set(keys))
    digests = _image_digests(ds, [i for i, _ in keys])
    path = cache.cache_path(kind, *depends_on)
    stored = cache.read(path, names) if use_file else {}
    out = {(i, c): stored[(digests[i], c)] for i, c in keys if (digests[i], c) in stored}
    todo = [k for k in keys if k not in out]
    if todo:
        new = compute(todo)
        out.update(new)
        if use_file:
            cache.write(path, {(digests[i], c): v for (i, c), v in new.items()}, names)
    return out


@torch.no_grad()
def heatmap_cache(t2p, ds: D.Dataset, examples, samples: int = 100, seed: int = 0,
                  cached: bool = True, progress: bool = True) -> dict[tuple[int, str], tuple]:
    """M_p and M_u (float16, 64x64) of F_T for each (image, command, ...) of ``examples``,
    with MC dropout (eqs. 3-5); kept in the disk cache unless ``cached=False``."""
    def compute(todo):
        bank, image, tensor, out = CommandBank(), None, None, {}
        for i, command in tqdm(todo, desc="M_p, M_u", disable=not progress):
            if i != image:
                image, tensor = i, images_to_tensor([ds.image(i)], t2p.config.input_size)
            w, n = bank.batch([command])
            m_p, m_u = mc_dropout_heatmaps(t2p, tensor, w, n, samples, seed=seed)
            out[(i, command)] = (m_p.half(), m_u.half())
        return out
    keys = [(e[0], e[1]) for e in examples]
    return _cached("heatmaps", (cache.model_digest(t2p), samples, seed), ds, keys, ("m_p", "m_u"),
                   compute, cached)


@torch.no_grad()
def feature_cache(t2p, ds: D.Dataset, keys, maps, vocabulary: Vocabulary = PAPER,
                  cached: bool = True, progress: bool = True) -> dict:
    """The grounded chooser's features (f, g) (``interaction.grounded.question_features``)
    for each (image, command) of ``keys``, with M_p, M_u from ``maps`` (``heatmap_cache``)."""
    def compute(todo):
        bank, image, out = CommandBank(), None, {}
        t2p.eval()
        for i, command in tqdm(todo, desc="F_T's view of the questions", disable=not progress):
            if i != image:
                image = i
                feats = t2p.encode_image(images_to_tensor([ds.image(i)], t2p.config.input_size))
                canon = augmented_heatmaps(t2p, feats, bank, canonical_commands(vocabulary))
            aug = augmented_heatmaps(t2p, feats, bank, augmented_commands(command, vocabulary))
            m_p, m_u = (m.float() for m in maps[(i, command)])
            out[(i, command)] = question_features(command, m_p, m_u, aug, canon, vocabulary)
        return out
    depends = (cache.model_digest(t2p), "maps T=100 seed 0", ",".join(vocabulary.labels))
    return _cached("grounded", depends, ds, keys, ("f", "g"), compute, cached)
