"""Graders for lesson 01 (word embeddings): used by the notebook as
``from it2p_lite.graders import lesson01 as checks``.
"""
from __future__ import annotations

import numpy as np

from .. import language as L
from .common import passed, refuse_shortcuts


def check_tokenize(fn) -> None:
    """``fn(command)`` -> lower-case alphabetic words, like ``language.tokenize``."""
    fn = refuse_shortcuts(fn, L.tokenize)
    cases = ["pick up the red block", "Pick up the RED block!", "  pick   up\tthe block \n",
             "pick up the block, on the left.", "the 2nd block from the left", "",
             "don't pick the upper-left one", "PURPLE"]
    for c in cases:
        ref = L.tokenize(c)
        got = fn(c)
        assert isinstance(got, list), f"fn({c!r}) should return a list, got {type(got).__name__}"
        assert got == ref, f"fn({c!r}) returned {got}, expected {ref}"
    passed("tokenize agrees with language.tokenize on 8 commands, incl. punctuation, digits and ''")


def check_cosine_similarity(fn) -> None:
    """``fn(a, b)`` -> the cosine of the angle between two vectors (a float in [-1, 1])."""
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=50), rng.normal(size=50)
    cases = [(a, b), (a, 3.0 * a), (a, -a), (5.0 * a, b), (np.array([1.0, 0.0]), np.array([0.0, 2.0])),
             (np.array([3.0, 4.0]), np.array([4.0, 3.0])), (rng.normal(size=300), rng.normal(size=300))]
    for k, (u, v) in enumerate(cases):
        ref = float(u @ v / (np.linalg.norm(u) * np.linalg.norm(v)))
        got = fn(u.copy(), v.copy())
        try:
            got = float(got)
        except (TypeError, ValueError):
            raise AssertionError(f"case {k}: fn should return one number, got {got!r}") from None
        if abs(got - ref) > 1e-5:
            hint = ""
            if abs(got - float(u @ v)) < 1e-5:
                hint = " (that is the plain dot product: divide by both vectors' lengths)"
            raise AssertionError(f"case {k}: got {got:.4f}, expected {ref:.4f}{hint}")
    passed("cosine_similarity is right on 7 pairs, incl. scaled, opposite and orthogonal vectors")


def check_pca_2d(fn) -> None:
    """``fn(X)`` -> (n, 2): the rows of X projected on its two main principal directions
    (X centred first). A column's sign is free."""
    rng = np.random.default_rng(2)
    xs = [rng.normal(size=(30, 5)) * np.array([5.0, 2.0, 1.0, 0.5, 0.1]) + 10.0,
          rng.normal(size=(41, 50)) + rng.normal(size=50) * 3]
    for k, x in enumerate(xs):
        xc = x - x.mean(0)
        _, _, vt = np.linalg.svd(xc, full_matrices=False)
        ref = xc @ vt[:2].T
        got = np.asarray(fn(x.copy()), dtype=np.float64)
        assert got.shape == ref.shape, f"case {k}: shape {got.shape}, expected {ref.shape}"
        for j in range(2):
            err = min(np.abs(got[:, j] - ref[:, j]).max(), np.abs(got[:, j] + ref[:, j]).max())
            if err > 1e-4:
                hint = ""
                if abs(got[:, j].mean()) > 1e-3:
                    hint = " (the projected points do not have mean 0: centre X first)"
                raise AssertionError(f"case {k}: component {j + 1} is off by up to {err:.4f} "
                                     f"(signs are ignored){hint}")
    passed("pca_2d matches an SVD of the centred data on 2 sets, up to the sign of each axis")
