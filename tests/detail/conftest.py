"""Synthetic sphere scenes with planted furrows (no shared data needed)."""

import numpy as np
import pytest

from lifelike.testing import detail as syn
from lifelike.detail._shading import normals_from_gradients
from lifelike.render.sh import directional_light
from lifelike.types import FaceMasks, Lighting, PixelSurface


def sphere_scene(size=384, furrows=True, textured=True, seed=1, light=None):
    h = w = size
    radius, cx, cy = 0.9 * size, size / 2, size / 2
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    rr = (xx - cx) ** 2 + (yy - cy) ** 2
    mask = rr < (0.42 * size) ** 2
    root = np.sqrt(radius**2 - rr)
    p0, q0 = (xx - cx) / root, (yy - cy) / root
    mm = 0.84 * size / 140
    fur = []
    if furrows:
        fur = [syn.Furrow("forehead", syn._curve((cx - 0.25 * w, cy - 0.25 * h), (cx + 0.25 * w, cy - 0.25 * h), 0.05), 0.8 * mm, 1.3 * mm),
               syn.Furrow("fold", syn._curve((cx - 0.22 * w, cy + 0.02 * h), (cx - 0.02 * w, cy + 0.3 * h), 0.08), 1.2 * mm, 2.0 * mm),
               syn.Furrow("cheek", syn._curve((cx + 0.1 * w, cy - 0.02 * h), (cx + 0.3 * w, cy - 0.08 * h), 0.04), 0.6 * mm, 1.0 * mm)]
    rng = np.random.default_rng(seed)
    if textured:
        from lifelike.testing.faces import skin_albedo
        albedo = skin_albedo(h, w, rng)
    else:
        albedo = np.ones((h, w, 3), np.float32) * np.array([0.8, 0.6, 0.5], np.float32)
    # from the upper right: no planted furrow runs along the light's image direction (those are
    # invisible to Lambertian shading, whatever the method)
    light = directional_light((0.5, -0.6, -0.62), colour=0.75, ambient=0.25) if light is None else light
    image, dz, labels = syn.render_detail_scene(p0, q0, mask, fur, albedo, light, rng)
    normals = normals_from_gradients(p0, q0)
    normals[~mask] = 0
    surface = PixelSurface(depth=np.where(mask, -root, np.nan), normals=normals, mask=mask)
    empty = np.zeros_like(mask)
    masks = FaceMasks(face=mask, eyes=empty, mouth=empty, brows=empty, lips=empty)
    lighting = Lighting(coefficients=light, albedo=albedo, skin_albedo=albedo[mask].mean(axis=0))
    return dict(image=image, surface=surface, masks=masks, lighting=lighting, dz=dz, labels=labels, furrows=fur, mm=mm)


@pytest.fixture(scope="session")
def furrow_scene():
    return sphere_scene()


@pytest.fixture(scope="session")
def flat_scene():
    return sphere_scene(furrows=False, textured=False)


@pytest.fixture(scope="session")
def make_sphere_scene():
    return sphere_scene
