"""Benchmark of the whole pipeline (issue 7): seconds per stage, total, peak memory and counts.

Every shared photo and the astronaut at native size and upscaled to 4 MP and 16 MP, each run in a
fresh process (so peak memory is that run's own), at the ``balanced`` preset by default. Prints
the table, the fitted exponent of time against pixel count (target: <= 1, linear), and writes JSON
with ``--json``. Targets on 2 cores: < 15 s for 1000x1000, < 60 s at 16 MP, < 4 GB peak at 16 MP.

    python benchmarks/pipeline.py [--json PATH] [--megapixels native 4 16] [--preset balanced] [--photos 028 071]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import print_table, shared_photos, write_json  # noqa: E402

_CHILD = r"""
import json, resource, shutil, sys, tempfile, time
from lifelike.pipeline import preset_options, reconstruct
from lifelike.outputs import write_outputs
photo, preset = sys.argv[1], sys.argv[2]
start = time.perf_counter()
character = reconstruct(photo, preset_options(preset))
out = tempfile.mkdtemp() + "/out"
write_outputs(character, out)
total = time.perf_counter() - start
shutil.rmtree(out, ignore_errors=True)
print("RESULT " + json.dumps({
    "seconds": character.seconds, "total": total,
    "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    "vertices": character.mesh.n_vertices,
    "wrinkles": 0 if character.detail is None else character.detail.n_wrinkles,
    "hairs": 0 if character.hair is None else character.hair.strands.n_strands,
    "blendshapes": 0 if character.rig is None else len(character.rig.names)}))
"""


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json")
    parser.add_argument("--megapixels", nargs="+", default=["native", "4", "16"])
    parser.add_argument("--preset", default="balanced")
    parser.add_argument("--photos", nargs="+", default=None, help="subset of photo names")
    args = parser.parse_args(argv)

    import cv2

    photos = shared_photos()
    if args.photos:
        photos = {k: v for k, v in photos.items() if k in args.photos}
    folder = Path(tempfile.mkdtemp())
    rows, records = [], []
    for name, pixels in photos.items():
        for mp in args.megapixels:
            factor = 1.0 if mp == "native" else float(np.sqrt(float(mp) * 1e6 / (pixels.shape[0] * pixels.shape[1])))
            image = cv2.resize(pixels, None, fx=factor, fy=factor, interpolation=cv2.INTER_CUBIC) if factor != 1 else pixels
            path = folder / f"{name}-{mp}.png"
            cv2.imwrite(str(path), (np.clip(image, 0, 1) * 255).astype(np.uint8)[:, :, ::-1])
            done = subprocess.run([sys.executable, "-c", _CHILD, str(path), args.preset], capture_output=True, text=True)
            line = next((l for l in done.stdout.splitlines() if l.startswith("RESULT ")), None)
            if line is None:
                print(f"{name} {mp}: failed: {done.stderr.strip()[-500:]}", file=sys.stderr)
                continue
            run = json.loads(line[7:])
            pixels_count = image.shape[0] * image.shape[1]
            records.append({"photo": name, "size": f"{image.shape[1]}x{image.shape[0]}", "pixels": pixels_count, **run})
            rows.append([name, f"{image.shape[1]}x{image.shape[0]}", run["total"], run["peak_mb"], run["vertices"],
                         run["wrinkles"], run["hairs"], run["blendshapes"],
                         " ".join(f"{k}={v:.1f}" for k, v in run["seconds"].items())])
    print_table(f"Whole pipeline, preset {args.preset} (seconds, MB)",
                ["photo", "size", "total s", "peak MB", "vertices", "wrinkles", "hairs", "shapes", "stages"], rows)
    exponent = None
    if len({r["pixels"] for r in records}) > 1:
        x = np.log([r["pixels"] for r in records])
        y = np.log([r["total"] for r in records])
        exponent = float(np.polyfit(x, y, 1)[0])
        print(f"\ntime ~ pixels^{exponent:.2f} (target <= 1: no faster than linear)")
    write_json(args.json, {"benchmark": "pipeline", "preset": args.preset, "runs": records, "exponent": exponent})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
