"""Coverage-guided fuzzing (atheris) of everything that parses user files.

Targets: the photo loader (``load_photo``), the mesh readers (OBJ, PLY, GLB via ``read_mesh``)
and the glTF template reader (``read_glb``). The only acceptable failure is our own
:class:`~lifelike.errors.LifelikeError`; anything else (IndexError, MemoryError, a hang...) is a
crash, reported by atheris with the input saved as ``crash-*``. Add every crash input to
``tests/data/fuzz-corpus/`` so ``tests/test_fuzz.py`` replays it forever.

    python fuzz/fuzz_loaders.py -max_total_time=600 -rss_limit_mb=2048 [corpus_dir]

The first input byte picks the target; the rest is the file's content.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import atheris

with atheris.instrument_imports():
    from lifelike.errors import LifelikeError
    from lifelike.io.gltf import read_glb
    from lifelike.io.images import load_photo
    from lifelike.io.formats import read_mesh

TARGETS = (".png", ".jpg", ".tif", ".webp", ".obj", ".ply", ".glb", "template.glb")
_FOLDER = Path(tempfile.mkdtemp(prefix="lifelike-fuzz-"))


def run_one(data: bytes) -> None:
    """Feed one input to the target its first byte selects."""
    if not data:
        return
    target = TARGETS[data[0] % len(TARGETS)]
    path = _FOLDER / ("input" + (".glb" if target == "template.glb" else target))
    path.write_bytes(data[1:])
    try:
        if target in (".png", ".jpg", ".tif", ".webp"):
            # A small bomb limit keeps the fuzzer fast; large declared sizes must be refused, not decoded.
            load_photo(path, bomb_pixels=4_000_000, max_pixels=1_000_000)
        elif target == "template.glb":
            read_glb(path, require_targets=True)
        else:
            read_mesh(path)
    except LifelikeError:
        pass


def _absolute(arg: str) -> str:
    if arg.startswith("-artifact_prefix="):
        prefix = arg.split("=", 1)[1]
        return "-artifact_prefix=" + os.path.abspath(prefix) + ("/" if prefix.endswith("/") else "")
    return arg if arg.startswith("-") else os.path.abspath(arg)


def main() -> None:
    global _FOLDER
    # Inputs go under a fixed relative name in the working folder: a random absolute path would reach
    # the error messages, whose string comparisons steer libFuzzer's mutations, and the same -seed
    # would then explore different inputs on different runs (CI relies on it being reproducible).
    argv = [sys.argv[0]] + [_absolute(arg) for arg in sys.argv[1:]]
    os.chdir(_FOLDER)
    _FOLDER = Path(".")
    os.environ.setdefault("OPENCV_IO_MAX_IMAGE_PIXELS", str(4_000_000))
    atheris.Setup(argv, run_one)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
