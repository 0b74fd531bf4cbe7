"""Facial hair, thesis chapter 3: detect hairs in one photo, trace them, and grow 3D strands.

Stages (Algorithm 2): :mod:`.zones` (where hair may grow, glasses), :mod:`.orientation`
(Gabor bank: M, O, H, Eqs. 3.1-3.4), :mod:`.tracing` (Eqs. 3.5-3.6), :mod:`.strand_model`
(Eqs. 3.7-3.9), :mod:`.fitting` and :mod:`.solver` (Eqs. 3.10-3.14), :mod:`.lashes` (eyelid
splines, sliding lash roots, full lash rows), :mod:`.realism`
(Eqs. 3.15-3.16, wrinkle blobs), :mod:`.detection` (:func:`detect_hairs`: zones to traces),
:mod:`.pipeline` (:func:`grow_hair`, with :class:`HairOptions` from :mod:`.options`), :mod:`.pictures`
and :mod:`.cards` (outputs).
"""

from .pipeline import HairOptions, HairResult, grow_hair, strands_from_set
from .zones import REGIONS, UPPER_REGIONS

__all__ = ["HairOptions", "HairResult", "grow_hair", "strands_from_set", "REGIONS", "UPPER_REGIONS"]
