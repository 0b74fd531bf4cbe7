"""Fixtures of the io tests: meshes, strands and blendshapes with known values.

The tests run under ``--import-mode=importlib`` (and ``tests/io`` cannot be a package named
``io``), so the builders are handed out as fixtures.
"""

from __future__ import annotations

import numpy as np
import pytest

from lifelike.io.units import ExportTransform
from lifelike.types import Mesh, Strands


def grid_mesh(h: int, w: int, rng: np.random.Generator | None = None, shuffle: bool = False) -> Mesh:
    """A wavy height-field grid in image space (y down, z away), one vertex per pixel, CCW as shown.

    With ``shuffle`` the vertices are stored in a random order (a writer that reorders them fails).
    """
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    z = 5.0 * np.sin(xx / 7.0) * np.cos(yy / 9.0)
    vertices = np.column_stack([xx.ravel(), yy.ravel(), z.ravel()])
    idx = np.arange(h * w).reshape(h, w)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    triangles = np.concatenate([np.column_stack([a, c, b]), np.column_stack([b, c, d])])
    uv = np.column_stack([xx.ravel() / (w - 1), 1.0 - yy.ravel() / (h - 1)])
    gx, gy = np.gradient(z)[1], np.gradient(z)[0]
    normals = np.column_stack([gx.ravel(), gy.ravel(), -np.ones(h * w)])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    if shuffle:
        order = (rng or np.random.default_rng(0)).permutation(h * w)
        inverse = np.argsort(order)
        return Mesh(vertices[order], inverse[triangles], normals[order], uv[order])
    return Mesh(vertices, triangles, normals, uv)


def sparse_targets(n: int, k: int, rng: np.random.Generator, moving: int = 100) -> dict[str, np.ndarray]:
    """``k`` named deltas, each moving ``moving`` random vertices (the rest exactly 0)."""
    out = {}
    for i in range(k):
        delta = np.zeros((n, 3))
        chosen = rng.choice(n, moving, replace=False)
        delta[chosen] = rng.normal(scale=2.0, size=(moving, 3))
        out[f"shape_{i:02d}"] = delta
    return out


def make_strands(rng: np.random.Generator, n_strands: int = 30) -> Strands:
    counts = rng.integers(3, 9, n_strands)
    points = np.concatenate([rng.uniform(0, 40, 3) + np.cumsum(rng.normal(size=(c, 3)), axis=0) for c in counts])
    widths = np.concatenate([np.linspace(0.8, 0.0, c) for c in counts])
    return Strands(points, counts.astype(np.int64), widths, (np.arange(n_strands) % 4).astype(np.int64))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


@pytest.fixture
def transform() -> ExportTransform:
    """0.5 mm per pixel, origin in the grid's middle."""
    return ExportTransform(scale=0.0005, origin=np.array([20.0, 15.0, 0.0]))


@pytest.fixture
def make_grid():
    return grid_mesh


@pytest.fixture
def make_targets():
    return sparse_targets


@pytest.fixture
def make_hair():
    return make_strands
