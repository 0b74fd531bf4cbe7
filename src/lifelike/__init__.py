"""lifelike: one photo of a face -> an animation-ready 3D character.

The pipeline follows the thesis "Lifelike Humans" (2020), one sub-package per stage:

photo (:mod:`lifelike.io.images`) -> face (:mod:`lifelike.face`: landmarks, coarse and
pixel-aligned mesh) -> lighting (:mod:`lifelike.lighting`) -> detail (:mod:`lifelike.detail`,
chapter 2) -> hair (:mod:`lifelike.hair`, chapter 3) -> rig (:mod:`lifelike.rig`, chapter 4)
-> exports (:mod:`lifelike.io`).
"""

from __future__ import annotations

import logging

__version__ = "0.1.0"

logging.getLogger(__name__).addHandler(logging.NullHandler())
