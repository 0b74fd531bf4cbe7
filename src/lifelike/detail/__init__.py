"""Detail stage (thesis chapter 2): the person's wrinkles, folds and scars in the geometry.

Entry point :func:`recover_detail`; :func:`refine_mesh` writes the detail onto anyone's mesh;
:mod:`lifelike.detail.maps` turns a result into the maps and pictures of the outputs.
"""

from lifelike.detail.model import Wrinkle
from lifelike.detail.recover import METHODS, DetailOptions, DetailResult, recover_detail
from lifelike.detail.refine import refine_mesh

__all__ = ["recover_detail", "refine_mesh", "DetailOptions", "DetailResult", "Wrinkle", "METHODS"]
