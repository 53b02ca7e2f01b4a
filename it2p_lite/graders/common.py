"""Shared by the lesson graders: the pass line every check prints, the numeric-array
coercion that the lesson 00 and 07 graders use, and the pick of the first hint that fits.
"""
from __future__ import annotations

import numpy as np


def passed(what: str) -> None:
    print(f"passed: {what}")


def _as_float_array(a, what):
    try:
        return np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError):
        raise AssertionError(f"{what} should be a numeric array, got {type(a).__name__}") from None


def first_hint(*cases: tuple[bool, str]) -> str:
    """The hint of the first (condition, hint) pair whose condition holds, else ""."""
    return next((hint for holds, hint in cases if holds), "")
