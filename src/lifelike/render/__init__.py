"""render stage: cameras, a vectorised z-buffer rasteriser and spherical-harmonics shading.

Used by the lighting fit (:mod:`lifelike.lighting`), by every synthetic ground-truth scene of the
benchmarks, and by the pictures in reports.
"""

from lifelike.render import raster, sh
from lifelike.render.camera import OrthographicCamera, PinholeCamera
from lifelike.render.raster import (
    Fragments,
    face_normals,
    interpolate,
    rasterize,
    render,
    render_normals,
    vertex_normals,
)

__all__ = ["OrthographicCamera", "PinholeCamera", *raster.__all__, "sh"]
