"""Detail stage (thesis chapter 2): the person's wrinkles, folds and scars in the geometry.

Entry points :func:`recover_detail` (the landmark oval) and :func:`recover_face` (with the forehead's pass); :func:`refine_mesh` writes the detail onto anyone's mesh;
:mod:`lifelike.detail.maps` turns a result into the maps and pictures of the outputs.
"""

from lifelike.detail.model import Wrinkle
from lifelike.detail.recover import METHODS, DetailOptions, DetailResult, recover_detail
from lifelike.detail.forehead import recover_face, recover_forehead
from lifelike.detail.refine import refine_mesh

__all__ = ["recover_detail", "recover_face", "recover_forehead", "refine_mesh", "DetailOptions", "DetailResult", "Wrinkle",
           "METHODS"]
