"""glTF 2.0: the GLB writer and the ``.glb`` / ``.gltf`` reader.

One file carries the whole character: the face mesh with the photo texture, the normal map and
per-vertex tangents; the expression blendshapes as named morph targets (sparse accessors where most
vertices stay still); the hair strands as a ``LINES`` primitive with custom ``_WIDTH`` and
``_REGION`` attributes and the *same* morph target names, so one slider moves skin and beard; and
an optional morph-weight animation. The JSON model is built with pygltflib; the binary chunk is
laid out here (4-byte aligned views), so the bytes are the same on every run.

The format is a package because writer and reader together exceed a module a reader can hold:
``_write`` (the GLB writer), ``_geometry`` (tangents and normal deltas), ``_read`` (the reader).
"""

from lifelike.io.gltf._geometry import vertex_tangents
from lifelike.io.gltf._read import read_glb
from lifelike.io.gltf._write import GltfTexture, glb_bytes, write_glb
from lifelike.io.scene import SPARSE_TOLERANCE, CharacterExport, MorphAnimation, MorphTargets, Scene

__all__ = ["write_glb", "glb_bytes", "read_glb", "GltfTexture", "vertex_tangents", "CharacterExport", "MorphTargets",
           "MorphAnimation", "Scene", "SPARSE_TOLERANCE"]
