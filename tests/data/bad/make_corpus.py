"""Generate the bad-input corpus: every case is made by code, none is a hand-made binary.

    python tests/data/bad/make_corpus.py OUTDIR [--face PHOTO]

``PHOTO`` is a real face photo to derive the face cases from (default: 071.jpg of the shared test data,
``$LIFELIKE_TEST_DATA`` or ../shared/data).
Writes the files into OUTDIR and ``OUTDIR/cases.json``: for each case its file, the command that
reads it, and the expected outcome (``"ok"`` or the exit code of its error class).
"""

from __future__ import annotations

import argparse
import io
import json
import struct
import sys
import zlib
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

REPO = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(REPO / "tests"))
from shared_data import PHOTOS  # noqa: E402  (tests/shared_data.py: $LIFELIKE_TEST_DATA or ../shared/data)

DEFAULT_FACE = PHOTOS / "071.jpg"

# Exit codes (lifelike.errors): kept literal here so the corpus documents them.
INPUT, DECODE, BOMB, NO_FACE, MESH, TEMPLATE, VIDEO, OUTPUT = 3, 4, 5, 6, 7, 8, 9, 11


def _png_header(width: int, height: int) -> bytes:
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"")) + chunk(b"IEND", b"")


def _save(path: Path, rgb: np.ndarray, **kw) -> Path:
    Image.fromarray(rgb).save(path, **kw)
    return path


def _exif_rotated(folder: Path, rgb: np.ndarray) -> list[dict]:
    """The upright face stored in each of the 8 EXIF orientations (pixels transformed inversely).

    Stored losslessly (PNG with an eXIf chunk) so that after the orientation the pixels are the
    upright ones exactly; one JPEG (orientation 6, what phone cameras write) is a plain success case.
    """
    inverse = {1: lambda a: a, 2: lambda a: a[:, ::-1], 3: lambda a: a[::-1, ::-1], 4: lambda a: a[::-1],
               5: lambda a: np.swapaxes(a, 0, 1), 6: lambda a: np.rot90(a, 1), 7: lambda a: np.swapaxes(a[::-1, ::-1], 0, 1),
               8: lambda a: np.rot90(a, -1)}
    cases = []
    for orientation, undo in inverse.items():
        image = Image.fromarray(np.ascontiguousarray(undo(rgb)))
        exif = image.getexif()
        exif[0x0112] = orientation
        path = folder / f"exif-{orientation}.png"
        image.save(path, exif=exif.tobytes())
        cases.append({"name": f"exif orientation {orientation}", "file": path.name, "command": "reconstruct",
                      "expect": "ok", "same_mesh_as": "upright.png"})
    image = Image.fromarray(np.ascontiguousarray(inverse[6](rgb)))
    exif = image.getexif()
    exif[0x0112] = 6
    image.save(folder / "exif-6-camera.jpg", quality=92, exif=exif.tobytes())
    cases.append({"name": "exif orientation 6 (JPEG)", "file": "exif-6-camera.jpg", "command": "reconstruct",
                  "expect": "ok"})
    return cases


def _mesh_files(folder: Path) -> list[dict]:
    good = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\n"
    files = {
        "nan-vertices.obj": good.replace("v 1 1 0", "v nan 1 0") + "f 1 2 3\nf 2 4 3\n",
        "index-out-of-range.obj": good + "f 1 2 3\nf 2 4 9\n",
        "degenerate-only.obj": good + "f 1 2 2\nf 3 3 3\n",
    }
    cases = []
    for name, text in files.items():
        (folder / name).write_text(text)
        cases.append({"name": name, "file": name, "command": "refine", "expect": MESH})
        cases.append({"name": name + " (transfer)", "file": name, "command": "transfer", "expect": MESH})
    return cases


def _template_without_targets(folder: Path) -> Path:
    sys.path.insert(0, str(REPO / "src"))
    from lifelike.io.gltf import write_glb
    from lifelike.io.scene import CharacterExport
    from lifelike.types import Mesh

    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    path = folder / "template-no-morph-targets.glb"
    write_glb(path, CharacterExport(Mesh(vertices, np.array([[0, 1, 2]]))))
    return path


def _video_without_face(folder: Path) -> Path:
    path = folder / "no-face.mp4"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 10, (160, 120))
    rng = np.random.default_rng(0)
    for _ in range(15):
        writer.write((rng.random((120, 160, 3)) * 255).astype(np.uint8))
    writer.release()
    return path


def make_corpus(folder: Path, face_photo: Path) -> list[dict]:
    """Write every case into ``folder``; returns the case list (also saved as cases.json)."""
    import skimage.data

    folder.mkdir(parents=True, exist_ok=True)
    face = np.asarray(Image.open(face_photo).convert("RGB").resize((480, 480), Image.LANCZOS))
    cases: list[dict] = []

    def case(name, file, expect, command="reconstruct", **extra):
        cases.append({"name": name, "file": Path(file).name, "command": command, "expect": expect, **extra})

    _save(folder / "upright.jpg", face, quality=95)
    case("upright face", "upright.jpg", "ok")
    _save(folder / "upright.png", face)
    (folder / "zero-bytes.jpg").write_bytes(b"")
    case("zero-byte file", "zero-bytes.jpg", INPUT)
    (folder / "text-renamed.jpg").write_text("this is a text file, not a photo\n" * 20)
    case("text renamed .jpg", "text-renamed.jpg", DECODE)
    for fmt in ("JPEG", "PNG"):
        buffer = io.BytesIO()
        Image.fromarray(face).save(buffer, fmt)
        name = f"truncated.{fmt.lower().replace('jpeg', 'jpg')}"
        (folder / name).write_bytes(buffer.getvalue()[: len(buffer.getvalue()) // 3])
        case(f"truncated {fmt}", name, DECODE)
    _save(folder / "one-pixel.png", face[:1, :1])
    case("1x1 image", "one-pixel.png", INPUT)
    (folder / "bomb-50000x50000.png").write_bytes(_png_header(50000, 50000))
    case("decompression bomb header", "bomb-50000x50000.png", BOMB)
    import tifffile

    tifffile.imwrite(folder / "sixteen-bit.tif", face.astype(np.uint16) * 257, photometric="rgb")
    case("16-bit TIFF", "sixteen-bit.tif", "ok")
    tifffile.imwrite(folder / "float.tif", face.astype(np.float32) / 255, photometric="rgb")
    case("float TIFF", "float.tif", "ok")
    Image.fromarray(face).convert("CMYK").save(folder / "cmyk.jpg", quality=95)
    case("CMYK JPEG", "cmyk.jpg", "ok")
    palette = Image.fromarray(face).convert("P", palette=Image.ADAPTIVE, colors=255)
    palette.save(folder / "palette-transparent.png", transparency=0)
    case("palette PNG with transparency", "palette-transparent.png", "ok")
    frames = [Image.fromarray(np.roll(face, 10 * k, axis=1)) for k in range(3)]
    frames[0].save(folder / "animated.gif", save_all=True, append_images=frames[1:], duration=100)
    case("animated GIF", "animated.gif", DECODE)
    cases.extend(_exif_rotated(folder, face))
    _save(folder / "no-face.png", skimage.data.coffee())
    case("photo with no face", "no-face.png", NO_FACE)
    _save(folder / "non-face-object.png", skimage.data.rocket())
    case("non-face object", "non-face-object.png", NO_FACE)
    two = np.full((480, 820, 3), 128, np.uint8)
    two[:, :480] = face
    two[120:420, 500:800] = np.asarray(Image.fromarray(face).resize((300, 300), Image.LANCZOS))
    _save(folder / "two-faces.png", two)
    case("two faces", "two-faces.png", "ok", warning="2 faces")
    _save(folder / "face-cut-by-border.png", np.ascontiguousarray(face[:, 250:]))
    case("face cut by the border", "face-cut-by-border.png", NO_FACE)
    tiny = np.full((400, 400, 3), 128, np.uint8)
    tiny[200:232, 200:232] = np.asarray(Image.fromarray(face).resize((32, 32), Image.LANCZOS))  # face ~15 px wide
    _save(folder / "face-15px.png", tiny)
    case("face 15 px wide", "face-15px.png", NO_FACE)
    cartoon = np.full((400, 400, 3), 240, np.uint8)
    cv2.ellipse(cartoon, (200, 210), (120, 150), 0, 0, 360, (90, 160, 230), -1)
    for x in (150, 250):
        cv2.circle(cartoon, (x, 170), 18, (255, 255, 255), -1)
        cv2.circle(cartoon, (x, 170), 8, (0, 0, 0), -1)
    cv2.ellipse(cartoon, (200, 280), (50, 20), 0, 0, 180, (40, 20, 120), 6)
    _save(folder / "cartoon-face.png", cartoon)
    case("cartoon face", "cartoon-face.png", NO_FACE)
    _save(folder / "path with spaces ü é 漢字.jpg", face, quality=95)
    case("path with spaces and unicode", "path with spaces ü é 漢字.jpg", "ok")
    _video_without_face(folder)
    case("video with no face", "no-face.mp4", VIDEO, command="animate")
    cases.extend(_mesh_files(folder))
    _template_without_targets(folder)
    case("template GLB without morph targets", "template-no-morph-targets.glb", TEMPLATE, command="template")
    case("unwritable output folder", "upright.jpg", OUTPUT, output="/sys/lifelike-out")
    case("full disk (file size limit)", "upright.jpg", OUTPUT, file_size_limit=200_000)
    (folder / "cases.json").write_text(json.dumps(cases, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
    return cases


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("outdir", type=Path)
    parser.add_argument("--face", type=Path, default=DEFAULT_FACE)
    args = parser.parse_args(argv)
    cases = make_corpus(args.outdir, args.face)
    print(f"wrote {len(cases)} cases to {args.outdir}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
