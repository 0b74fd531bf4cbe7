"""lifelike: one photo of a face -> an animation-ready 3D character.

The pipeline follows the thesis "Lifelike Humans" (2020), one sub-package per stage:

photo (:mod:`lifelike.io.images`) -> face (:mod:`lifelike.face`: landmarks, coarse and
pixel-aligned mesh) -> lighting (:mod:`lifelike.lighting`) -> detail (:mod:`lifelike.detail`,
chapter 2) -> hair (:mod:`lifelike.hair`, chapter 3) -> rig (:mod:`lifelike.rig`, chapter 4)
-> exports (:mod:`lifelike.io`).
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

__version__ = "0.1.0"
__all__ = ["reconstruct", "ReconstructOptions", "Character", "__version__"]

logging.getLogger(__name__).addHandler(logging.NullHandler())

if TYPE_CHECKING:
    from lifelike.pipeline import Character, ReconstructOptions, reconstruct


def __getattr__(name: str):
    """``lifelike.reconstruct`` and friends, imported on first use (``import lifelike`` stays light)."""
    if name in ("reconstruct", "ReconstructOptions", "Character"):
        from lifelike import pipeline

        return getattr(pipeline, name)
    raise AttributeError(f"module 'lifelike' has no attribute {name!r}")
