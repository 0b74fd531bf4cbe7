"""Pictures of a rig: the contact sheet of Fig. 4.5 and the super-triangle regions of Fig. 4.3.

Both render with the project's rasteriser (grey Lambert shading, orthographic, frontal) and save a
PNG with matplotlib; nothing here is needed to build a rig.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import numpy as np

from lifelike.render.raster import interpolate, rasterize, vertex_normals
from lifelike.render.sh import directional_light, shading
from lifelike.rig.regions import SUPER_TRIANGLES, face_frame, region_points

__all__ = ["render_shapes", "contact_sheet", "draw_regions"]

_FLIP = np.array([1.0, -1.0, -1.0])


def render_shapes(shapes: Sequence[np.ndarray], triangles: np.ndarray, size: int = 384, *,
                  yup: bool = False, crop: np.ndarray | None = None) -> list[np.ndarray]:
    """Grey renderings ``(size, size)`` float of several poses of one mesh, framed alike.

    Parameters
    ----------
    shapes : sequence of (n, 3) float
        Vertex positions; the first one fixes the framing.
    yup : bool
        The shapes are Y up / facing +Z (templates); otherwise image space (y down, facing -z).
    crop : (k, 3) float, optional
        Points (e.g. the landmarks, same space) to frame instead of the whole first shape.
    """
    flip = _FLIP if yup else np.ones(3)
    ref = (shapes[0] if crop is None else np.asarray(crop)) * flip
    lo, hi = ref[:, :2].min(0), ref[:, :2].max(0)
    pad = 0.12 * (hi - lo).max()
    lo, hi = lo - pad, hi + pad
    scale = (size - 1) / (hi - lo).max()
    centre = (lo + hi) / 2
    light = directional_light((0.35, -0.45, -1.0), ambient=0.2)
    out = []
    for v in shapes:
        s = np.asarray(v, np.float64) * flip
        screen = np.empty_like(s)
        screen[:, :2] = (s[:, :2] - centre) * scale + (size - 1) / 2
        screen[:, 2] = s[:, 2] * scale
        frags = rasterize(screen, triangles, size, size)
        # shaded where the mesh covers the picture only (the background is white anyway)
        n = interpolate(frags, vertex_normals(screen, triangles))[frags.mask]
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        if np.mean(n[:, 2]) > 0:  # wound the other way: face the light anyway
            n = -n
        img = np.ones((size, size))
        img[frags.mask] = np.clip(shading(n, light)[:, 0], 0, 1)
        out.append(img)
    return out


def contact_sheet(rest: np.ndarray, triangles: np.ndarray, deltas: np.ndarray, names: Sequence[str],
                  path: str | os.PathLike, *, yup: bool = False, size: int = 320, columns: int = 8,
                  crop: np.ndarray | None = None, title: str | None = None) -> Path:
    """Save the target at rest and with each expression side by side (Fig. 4.5) as a PNG.

    Parameters
    ----------
    rest : (n, 3) float
    triangles : (m, 3) int
    deltas : (K, n, 3) float
    names : K str
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shapes = [rest] + [rest + d for d in deltas]
    labels = ["neutral"] + list(names)
    images = render_shapes(shapes, triangles, size, yup=yup, crop=crop)
    cols = min(columns, len(images))
    rows = -(-len(images) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(2.2 * cols, 2.4 * rows), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, img, label in zip(axes.ravel(), images, labels):
        ax.imshow(img, cmap="gray", vmin=0, vmax=1)
        ax.set_title(label, fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def draw_regions(vertices: np.ndarray, labels: np.ndarray, landmarks68: np.ndarray, path: str | os.PathLike,
                 *, title: str = "") -> Path:
    """Save the frontal super-triangle layout ``T(L)`` over a mesh's vertices coloured by region."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    frame = face_frame(landmarks68)
    p = frame.project(vertices)
    corners = region_points(frame.project(landmarks68))
    fig, ax = plt.subplots(figsize=(7, 8))
    rng = np.random.default_rng(0)
    colours = rng.random((len(SUPER_TRIANGLES), 3)) * 0.8 + 0.1
    ax.scatter(p[:, 0], p[:, 1], s=1.0, c=colours[labels], linewidths=0)
    ax.triplot(corners[:, 0], corners[:, 1], SUPER_TRIANGLES, color="k", lw=0.6)
    ax.plot(corners[:68, 0], corners[:68, 1], "r.", ms=4)
    ax.plot(corners[68:, 0], corners[68:, 1], "b.", ms=4)
    ax.set_aspect("equal")
    ax.set_title(title or f"{len(SUPER_TRIANGLES)} super-triangles over 68 landmarks + 27 virtual points")
    ax.axis("off")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
