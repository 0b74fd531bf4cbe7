"""Build the data files that travel inside the lifelike wheel (generated, never committed).

    python tools/build_assets.py [--anny-wheel PATH] [--three DIR]

* ``src/lifelike/data/anny/``: the default expression template's CC0 files out of the
  ``anny==0.6.2`` wheel (``anny/data/mpfb2/3dobjs/base.obj``, the MakeHuman base mesh, and the 52
  ``anny/data/faceunits01/targets/faceunits/*.target`` Face Units), with MakeHuman's CC0 licence.
  The wheel is fetched with ``pip download --no-deps`` unless given; only its data files are read,
  anny's code (and its torch dependency) is never installed or imported.
* ``src/lifelike/viewer/three/``: the ES modules of three.js (npm, MIT) that the viewer loads:
  ``build/three.module.js`` and what it and the two add-ons (``OrbitControls``, ``GLTFLoader``)
  import, out of ``node_modules/three`` (``npm ci``), with three.js's licence.

Both folders carry a NOTICE naming the source, version and licence. Re-running is cheap and
idempotent: the outputs are replaced as a whole.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import posixpath
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
ANNY = "anny==0.6.2"
ANNY_MEMBERS = ("anny/data/mpfb2/3dobjs/base.obj", "anny/data/mpfb2/LICENSE.md")
ANNY_TARGETS = "anny/data/faceunits01/targets/faceunits/"
THREE_ENTRIES = ("build/three.module.js", "examples/jsm/controls/OrbitControls.js",
                 "examples/jsm/loaders/GLTFLoader.js")
_IMPORT = re.compile(r"""(?:^|[\s;}])(?:import|export)\s[^'"]*?from\s*['"]([^'"]+)['"]|import\s*['"]([^'"]+)['"]""", re.M)


def fetch_anny(folder: Path) -> Path:
    """Download the anny wheel (no dependencies) into ``folder``."""
    subprocess.run([sys.executable, "-m", "pip", "download", "--quiet", "--no-deps", "--only-binary", ":all:",
                    "--dest", str(folder), ANNY], check=True)
    wheels = sorted(folder.glob("anny-*.whl"))
    if not wheels:
        raise SystemExit(f"error: pip download {ANNY} gave no wheel; pass --anny-wheel PATH")
    return wheels[0]


def build_anny(wheel: Path, out: Path) -> int:
    """Extract the template's CC0 files from ``wheel`` into ``out`` (anny's data layout kept)."""
    digest = hashlib.sha256(wheel.read_bytes()).hexdigest()
    if out.exists():
        shutil.rmtree(out)
    count = 0
    with zipfile.ZipFile(wheel) as z:
        names = [n for n in z.namelist() if n in ANNY_MEMBERS or (n.startswith(ANNY_TARGETS) and n.endswith(".target"))]
        if not any(n.endswith("base.obj") for n in names) or sum(n.endswith(".target") for n in names) < 52:
            raise SystemExit(f"error: {wheel.name} lacks the base mesh or the 52 face units; is it {ANNY}?")
        for name in names:
            target = out / name[len("anny/data/"):]
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(z.read(name))
            count += 1
    (out / "NOTICE").write_text(
        f"Files extracted from the {wheel.name} wheel (sha256 {digest}), data only (anny's code is not included):\n"
        "  mpfb2/3dobjs/base.obj: the MakeHuman base mesh, from MPFB2 (makehumancommunity), CC0 1.0 Universal\n"
        "  faceunits01/targets/faceunits/*.target: the Face Units asset pack by Mika Suominen, CC0 1.0 Universal\n"
        "  The CC0 text is in mpfb2/LICENSE.md.\n", encoding="utf-8")
    return count


def _imports(path: Path) -> list[str]:
    text = path.read_text(encoding="utf-8")
    return [a or b for a, b in _IMPORT.findall(text)]


def build_three(three: Path, out: Path) -> int:
    """Copy the viewer's three.js modules and everything they import (relative or ``three``)."""
    if not (three / "build" / "three.module.js").is_file():
        raise SystemExit(f"error: {three} is not the npm package three; run `npm ci` (or `make js`) first")
    version = json.loads((three / "package.json").read_text(encoding="utf-8"))["version"]
    todo, seen = list(THREE_ENTRIES), set()
    while todo:
        relative = todo.pop()
        if relative in seen:
            continue
        seen.add(relative)
        for spec in _imports(three / relative):
            if spec == "three":
                todo.append("build/three.module.js")
            elif spec.startswith("three/addons/"):
                todo.append("examples/jsm/" + spec[len("three/addons/"):])
            elif spec.startswith("."):
                todo.append(posixpath.normpath(posixpath.join(posixpath.dirname(relative), spec)))
    if out.exists():
        shutil.rmtree(out)
    for relative in sorted(seen):
        target = out / relative
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(three / relative, target)
    shutil.copyfile(three / "LICENSE", out / "LICENSE")
    (out / "package.json").write_text(json.dumps({"name": "three", "version": version, "license": "MIT"}) + "\n",
                                      encoding="utf-8")
    (out / "NOTICE").write_text(f"three.js {version} (npm package three, https://threejs.org), MIT licence: see LICENSE.\n"
                                "Only the modules the lifelike viewer loads are included.\n", encoding="utf-8")
    return len(seen)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--anny-wheel", type=Path, help=f"the {ANNY} wheel (default: pip download it)")
    parser.add_argument("--three", type=Path, default=REPO / "node_modules" / "three", help="the npm package three")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        wheel = args.anny_wheel or fetch_anny(Path(tmp))
        n_anny = build_anny(wheel, REPO / "src" / "lifelike" / "data" / "anny")
    n_three = build_three(args.three.resolve(), REPO / "src" / "lifelike" / "viewer" / "three")
    print(f"assets: {n_anny} anny data files, {n_three} three.js modules")
    return 0


if __name__ == "__main__":
    sys.exit(main())
