"""io stage: the photo reader and every file the product reads or writes.

One module per format, each turning the same result objects (:class:`~lifelike.types.Mesh`,
:class:`~lifelike.types.Strands`, blendshape deltas) into that format, all written atomically:

* :mod:`lifelike.io.obj` -- OBJ + MTL + texture
* :mod:`lifelike.io.ply` -- binary PLY with per-vertex extra attributes
* :mod:`lifelike.io.gltf` -- GLB with texture, normal map, morph targets, hair lines, animation
* :mod:`lifelike.io.usd` -- USD with UsdPreviewSurface, UsdSkel blendshapes, BasisCurves hair
* :mod:`lifelike.io.meshfile` -- readers of the meshes and templates users give us
* :mod:`lifelike.io.units` -- image space -> metres, Y up (63 mm interocular distance)
* :mod:`lifelike.io.atomic` -- no partial file is ever left behind

Import the format modules directly (``from lifelike.io.gltf import write_glb``); this package
imports nothing heavy by itself.
"""
