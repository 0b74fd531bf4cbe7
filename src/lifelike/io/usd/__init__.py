"""OpenUSD: the writer (``.usda`` text, ``.usdz`` package, UsdSkel blendshapes, BasisCurves hair)
and the reader of USD rigs.

A package like :mod:`lifelike.io.gltf`: ``_write`` (the stage's layout is documented there) and
``_read``.
"""

from lifelike.io.usd._read import read_usd
from lifelike.io.usd._write import TIME_CODES_PER_SECOND, write_usd

__all__ = ["write_usd", "read_usd", "TIME_CODES_PER_SECOND"]
