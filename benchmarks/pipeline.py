"""Benchmark of the whole pipeline: seconds per stage, total, peak memory and counts.

Every shared photo and the astronaut at native size and upscaled to 4 MP and 16 MP, each run in a
fresh process (so peak memory is that run's own), at the ``balanced`` preset by default. Prints
the table, the fitted exponent of time against pixel count (target: <= 1, linear), and writes JSON
with ``--json``. Targets on 2 cores: < 15 s for 1000x1000, < 60 s at 16 MP, < 4 GB peak at 16 MP.

Wall seconds on a shared machine measure the other users too, so each run also reports its CPU
seconds (user + system of the process, in total and per stage; OpenCV's threads count twice)
and the 1-minute load average before it started: compare wall times only between runs at a similar load.
``--repeat N`` runs each size N times and reports medians; ``--fresh-cache`` gives every run an
empty template cache (as on CI: the first rig then builds the anny templates).

    python benchmarks/pipeline.py [--json PATH] [--megapixels native 4 16] [--preset balanced] [--photos 028 071]
                                  [--repeat 1] [--fresh-cache]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import print_table, shared_photos, write_json  # noqa: E402

_CHILD = r"""
import json, os, resource, shutil, sys, tempfile, time
from lifelike.pipeline import preset_options, reconstruct
from lifelike.outputs import write_outputs
photo, preset = sys.argv[1], sys.argv[2]
marks = []  # (stage, CPU seconds when it started): reconstruct calls progress at each stage's start
start = time.perf_counter()
character = reconstruct(photo, preset_options(preset), progress=lambda name: marks.append((name, time.process_time())))
marks.append(("export", time.process_time()))
out = tempfile.mkdtemp() + "/out"
write_outputs(character, out)
marks.append(("end", time.process_time()))
total = time.perf_counter() - start
cpu_seconds = {name: round(marks[k + 1][1] - t, 3) for k, (name, t) in enumerate(marks[:-1])}
shutil.rmtree(out, ignore_errors=True)
usage = resource.getrusage(resource.RUSAGE_SELF)
print("RESULT " + json.dumps({
    "seconds": character.seconds, "cpu_seconds": cpu_seconds, "total": total, "cpu": usage.ru_utime + usage.ru_stime,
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
    parser.add_argument("--repeat", type=int, default=1, help="runs per size (medians reported)")
    parser.add_argument("--fresh-cache", action="store_true", help="an empty template cache for every run")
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
            runs = []
            for _ in range(args.repeat):
                env = dict(os.environ)
                if args.fresh_cache:
                    env["XDG_CACHE_HOME"] = tempfile.mkdtemp(prefix="lifelike-cache-")
                load = os.getloadavg()[0]
                done = subprocess.run([sys.executable, "-c", _CHILD, str(path), args.preset], capture_output=True,
                                      text=True, env=env)
                line = next((l for l in done.stdout.splitlines() if l.startswith("RESULT ")), None)
                if line is None:
                    print(f"{name} {mp}: failed (exit {done.returncode}): {done.stderr.strip()[-500:]}", file=sys.stderr)
                    continue
                runs.append({**json.loads(line[7:]), "load": load})
            if not runs:
                continue
            run = _median_run(runs)
            pixels_count = image.shape[0] * image.shape[1]
            records.append({"photo": name, "size": f"{image.shape[1]}x{image.shape[0]}", "pixels": pixels_count,
                            **run, "repeats": len(runs)})
            rows.append([name, f"{image.shape[1]}x{image.shape[0]}", run["total"], run["cpu"], run["load"],
                         run["peak_mb"], run["vertices"], run["wrinkles"], run["hairs"], run["blendshapes"],
                         " ".join(f"{k}={v:.1f}" for k, v in run["seconds"].items()),
                         " ".join(f"{k}={v:.1f}" for k, v in run["cpu_seconds"].items())])
    print_table(f"Whole pipeline, preset {args.preset} (seconds, MB)",
                ["photo", "size", "total s", "cpu s", "load", "peak MB", "vertices", "wrinkles", "hairs", "shapes",
                 "stages (wall s)", "stages (CPU s)"], rows)
    exponent = cpu_exponent = None
    if len({r["pixels"] for r in records}) > 1:
        x = np.log([r["pixels"] for r in records])
        exponent = float(np.polyfit(x, np.log([r["total"] for r in records]), 1)[0])
        cpu_exponent = float(np.polyfit(x, np.log([r["cpu"] for r in records]), 1)[0])
        print(f"\ntime ~ pixels^{exponent:.2f} (CPU time ~ pixels^{cpu_exponent:.2f}; target <= 1: no faster than linear)")
    write_json(args.json, {"benchmark": "pipeline", "preset": args.preset, "runs": records, "exponent": exponent,
                           "cpu_exponent": cpu_exponent})
    return 0


def _median_run(runs: list[dict]) -> dict:
    """Medians of the numbers over repeated runs (seconds per stage too); counts from the first."""
    first = dict(runs[0])
    for key in ("total", "cpu", "load", "peak_mb"):
        first[key] = float(statistics.median(r[key] for r in runs))
    for key in ("seconds", "cpu_seconds"):
        first[key] = {k: float(statistics.median(r[key].get(k, 0.0) for r in runs)) for k in first[key]}
    return first


if __name__ == "__main__":
    raise SystemExit(main())
