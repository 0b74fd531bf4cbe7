"""io stage: the photo reader and every file the product reads or writes.

One module (or package) per format, each with its reader and its writer; the writers take one
export model (:class:`lifelike.io.scene.CharacterExport`) and the scene readers return one
format-neutral :class:`lifelike.io.scene.Scene`; all files are written atomically:

* :mod:`lifelike.io.images` -- photos in (EXIF, bomb check, pixel limit), PNG out
* :mod:`lifelike.io.obj` -- OBJ + MTL + texture
* :mod:`lifelike.io.ply` -- binary PLY with per-vertex extra attributes
* :mod:`lifelike.io.gltf` -- GLB with texture, normal map, morph targets, hair lines, animation
* :mod:`lifelike.io.usd` -- USD with UsdPreviewSurface, UsdSkel blendshapes, BasisCurves hair
* :mod:`lifelike.io.scene` -- the export model and the scene the readers return
* :mod:`lifelike.io.formats` -- :func:`~lifelike.io.formats.read_mesh`: suffix -> reader
* :mod:`lifelike.io.jsondata` -- results as JSON data (result.json, glTF extras)
* :mod:`lifelike.io.units` -- image space -> metres, Y up (63 mm interocular distance)
* :mod:`lifelike.io.atomic` -- no partial file is ever left behind

The checks every reader shares (mesh validation, file reading, polygon fans) live in the private
``lifelike.io._validate``. Import the format modules directly (``from lifelike.io.gltf import
write_glb``); this package imports nothing heavy by itself.
"""
