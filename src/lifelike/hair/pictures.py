"""Pictures of the hair stage: M, O (colour-coded) and H like Fig. 3.2; the traced hairs coloured by
group (Fig. 3.3); the strands over the photo and from the side (Figs. 3.6/3.7).

Every function returns an ``(h, w, 3) uint8`` RGB image; :func:`save_pictures` writes them as PNG.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from lifelike.io.images import save_png

from .pipeline import HairResult

__all__ = ["response_picture", "orientation_picture", "mask_picture", "traces_picture", "strands_picture",
           "side_picture", "save_pictures"]

_REGION_COLOURS = np.array([[230, 40, 40], [240, 160, 20], [40, 110, 240], [30, 200, 90]], np.uint8)


def response_picture(result: HairResult) -> np.ndarray:
    """``M`` (Eq. 3.2) in a perceptual colour map, scaled to its 99th percentile."""
    m = result.maps.response
    top = float(np.percentile(m[result.maps.region], 99)) if result.maps.region.any() else 1.0
    u8 = np.clip(m / max(top, 1e-9) * 255, 0, 255).astype(np.uint8)
    return cv2.cvtColor(cv2.applyColorMap(u8, cv2.COLORMAP_VIRIDIS), cv2.COLOR_BGR2RGB)


def orientation_picture(result: HairResult) -> np.ndarray:
    """``O`` (Eq. 3.3): hue = orientation (period 180 degrees), brightness = ``M``."""
    maps = result.maps
    top = float(np.percentile(maps.response[maps.region], 99)) if maps.region.any() else 1.0
    hsv = np.zeros(maps.orientation.shape + (3,), np.uint8)
    hsv[..., 0] = np.round(maps.orientation / np.pi * 179).astype(np.uint8)
    hsv[..., 1] = 255
    hsv[..., 2] = np.clip(maps.response / max(top, 1e-9) * 255, 0, 255).astype(np.uint8)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)


def mask_picture(result: HairResult) -> np.ndarray:
    """``H`` (Eq. 3.4): hair white, the analysed region grey."""
    out = np.zeros(result.maps.hair.shape + (3,), np.uint8)
    out[result.maps.region] = 60
    out[result.maps.hair] = 255
    return out


def _photo_u8(pixels: np.ndarray) -> np.ndarray:
    return np.clip(np.asarray(pixels) * 255, 0, 255).astype(np.uint8)


def traces_picture(result: HairResult, pixels: np.ndarray) -> np.ndarray:
    """Traced hairs over a darkened photo, one colour per k-means group, roots as dots."""
    out = (_photo_u8(pixels) * 0.4).astype(np.uint8)
    rng = np.random.default_rng(7)  # fixed palette, not part of the result
    palette = rng.integers(60, 256, (max(1, int(result.trace_group.max(initial=0)) + 1), 3))
    thick = max(1, int(round(out.shape[0] / 1000)))
    for path, grp in zip(result.traces, result.trace_group):
        colour = (90, 90, 90) if grp < 0 else tuple(int(c) for c in palette[grp])
        cv2.polylines(out, [np.round(path).astype(np.int32)], False, colour, thick, cv2.LINE_AA)
        if grp >= 0:
            cv2.circle(out, tuple(int(v) for v in np.round(path[0])), thick + 1, (255, 255, 255), -1)
    return out


def strands_picture(result: HairResult, pixels: np.ndarray) -> np.ndarray:
    """The 3D strands projected over the photo, coloured by region (fitted: solid, added: lighter)."""
    out = _photo_u8(pixels).copy()
    s = result.strands
    pts = np.split(s.points[:, :2], np.cumsum(s.counts)[:-1]) if s.n_strands else []
    thick = max(1, int(round(out.shape[0] / 1000)))
    added = result.strand_set.added
    for i, p in enumerate(pts):
        col = _REGION_COLOURS[s.region[i]].astype(int)
        if added[i]:
            col = (col + 255) // 2
        cv2.polylines(out, [np.round(p).astype(np.int32)], False, tuple(int(c) for c in col), thick, cv2.LINE_AA)
    return out


def side_picture(result: HairResult, surface_depth: np.ndarray | None = None, size: int = 800) -> np.ndarray:
    """The strands seen from the subject's left side (orthographic): z to the right, y down.

    ``surface_depth`` (h, w), when given, draws the face profile (the minimum depth per row).
    """
    s = result.strands
    out = np.full((size, size, 3), 255, np.uint8)
    if s.n_strands == 0:
        return out
    yz = s.points[:, [2, 1]]
    lo, hi = yz.min(axis=0), yz.max(axis=0)
    if surface_depth is not None and np.isfinite(surface_depth).any():
        rows = np.nonzero(np.isfinite(surface_depth).any(axis=1))[0]
        prof = np.nanmin(surface_depth[rows], axis=1)
        lo = np.minimum(lo, [prof.min(), rows.min()])
        hi = np.maximum(hi, [prof.max(), rows.max()])
    scale = 0.9 * size / max(float(np.max(hi - lo)), 1e-9)
    off = 0.05 * size - lo * scale
    if surface_depth is not None and np.isfinite(surface_depth).any():
        line = np.stack([prof * scale + off[0], rows * scale + off[1]], axis=1)
        cv2.polylines(out, [np.round(line).astype(np.int32)], False, (150, 150, 150), 2, cv2.LINE_AA)
    pts = np.split(yz * scale + off, np.cumsum(s.counts)[:-1])
    for i, p in enumerate(pts):
        col = tuple(int(c) for c in _REGION_COLOURS[s.region[i]])
        cv2.polylines(out, [np.round(p).astype(np.int32)], False, col, 1, cv2.LINE_AA)
    return out


def save_pictures(result: HairResult, pixels: np.ndarray, folder: str | Path, *,
                  surface_depth: np.ndarray | None = None, prefix: str = "hair_") -> dict:
    """Write every picture as PNG into ``folder``.

    Returns
    -------
    dict
        ``{name: path}`` of the written files.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    images = {"M": response_picture(result), "O": orientation_picture(result), "H": mask_picture(result),
              "traces": traces_picture(result, pixels), "strands": strands_picture(result, pixels),
              "side": side_picture(result, surface_depth)}
    out = {}
    for name, img in images.items():
        path = folder / f"{prefix}{name}.png"
        save_png(path, img)
        out[name] = str(path)
    return out
