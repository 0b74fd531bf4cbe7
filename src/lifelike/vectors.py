"""Small vector helpers shared by every stage."""

from __future__ import annotations

import numpy as np

__all__ = ["unit_rows"]


def unit_rows(a: np.ndarray) -> np.ndarray:
    """``a`` with each vector along the last axis scaled to unit length; zero (and NaN) vectors become zero."""
    length = np.linalg.norm(a, axis=-1, keepdims=True)
    return np.where(length > 0, a / np.where(length > 0, length, 1.0), 0.0)
