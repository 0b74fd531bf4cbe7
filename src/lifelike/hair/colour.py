"""Colour per strand, sampled from the photo (grey, white, red and black beards keep their colour).

A strand's colour is the mean photo colour along its projection, each point weighted by whether it
lies on a hair centre line of ``H`` (Eq. 3.4): between the hairs the photo shows skin, on the
ridges the hair itself. The photo is sRGB; strands carry linear RGB, as glTF's ``COLOR_0`` and
USD's ``displayColor`` expect.
"""

from __future__ import annotations

import cv2
import numpy as np

from lifelike.types import Strands

__all__ = ["strand_colours", "srgb_to_linear"]


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 decoding of ``c`` in [0, 1]."""
    c = np.clip(np.asarray(c, np.float64), 0.0, 1.0)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def strand_colours(pixels: np.ndarray, strands: Strands, hair: np.ndarray | None = None, *,
                   ridge_weight: float = 4.0) -> np.ndarray:
    """``(S, 3)`` linear RGB of each strand.

    Parameters
    ----------
    pixels : (h, w, 3) float sRGB in [0, 1]
    strands : Strands
        Image-space points (x, y are photo pixels).
    hair : (h, w) bool, optional
        ``H`` at the photo's resolution: points on it count ``1 + ridge_weight`` times.
    """
    if strands.n_strands == 0:
        return np.zeros((0, 3))
    xy = np.asarray(strands.points[:, :2], np.float32)
    img = np.ascontiguousarray(pixels, np.float32)
    # remap's maps are images (< 32767 a side): lay the points out in rows of 1024.
    n = len(xy)
    rows = -(-n // 1024)
    grid = np.zeros((rows * 1024, 2), np.float32)
    grid[:n] = xy
    grid = grid.reshape(rows, 1024, 2)
    col = cv2.remap(img, grid[..., 0].copy(), grid[..., 1].copy(), cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    col = col.reshape(-1, 3)[:n].astype(np.float64)
    weight = np.ones(len(xy))
    if hair is not None:
        h, w = hair.shape
        ij = np.clip(np.round(xy).astype(int), 0, [w - 1, h - 1])
        weight += ridge_weight * hair[ij[:, 1], ij[:, 0]]
    starts = np.concatenate([[0], np.cumsum(strands.counts)[:-1]])
    total = np.add.reduceat(weight, starts)
    mean = np.add.reduceat(col * weight[:, None], starts, axis=0) / total[:, None]
    return srgb_to_linear(mean)
