"""Batch benchmark: photos per minute on 1 and 2 local workers, Dask and Ray clusters.

The photo set is the shared CC0 portraits and their mirror images at several sizes (default 24
photos: 4 portraits x 2 mirrors x 3 sizes of 240/300/360 px, meshed at ``--stride 2`` so that a
photo takes seconds, not a minute: the rig's cost follows the vertex count), written to a
temporary folder. ``--sizes 500,750,1000 --stride 0`` runs full-size photos at the default stride.
Each configuration runs the whole set through :func:`lifelike.batch.run_batch` into a fresh
OUTDIR, from cold workers (loky's reusable pool is shut down before each local run);
``--repeats`` > 1 goes round the configurations that many times and reports medians.

Per configuration:

* ``photos/min``: photos / (wall time after the back-end is up) x 60; ``incl. start`` counts the
  start of the pool or cluster too;
* ``speed-up``: photos/min over the 1-worker local run;
* ``vs local``: photos/min over local's at the same worker count, the median of the per-round
  ratios (each round runs every configuration back to back);
* ``overhead s/photo``: (wall after start x workers - sum of the per-photo job seconds measured
  inside the workers) / photos: what the scheduler, transfers, worker imports and the idle
  tail cost each photo;
* ``CPU s/photo``: CPU time of the worker during each job: on a machine shared with other
  sessions (Linux autogroup shares the CPU per session, not per process) the wall-clock speed-up
  of more workers is capped by the session's share, while this column shows what a photo costs.

Targets: 2 local workers >= 1.7x one; Dask and Ray within 15 % of local at the same worker count;
overhead < 0.5 s/photo. The machine's cores may be shared: the table prints the load average.

Run: ``python benchmarks/batch.py [--photos 24] [--workers 2] [--backends local,dask,ray] [--sizes 240,300,360]
[--stride 2] [--repeats 1] [--json PATH]``.
"""

from __future__ import annotations

import argparse
import importlib.util
import logging
import os
import sys
import tempfile
from pathlib import Path

from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import PHOTOS, median, print_table, write_json  # noqa: E402

from lifelike.batch import run_batch  # noqa: E402
from lifelike.pipeline import ReconstructOptions  # noqa: E402

SIZES = (240, 300, 360)
MODULES = {"dask": "distributed", "ray": "ray"}


def make_photos(folder: Path, count: int, sizes=SIZES) -> list[Path]:
    """``count`` photos: every shared portrait, mirrored or not, at each size (cycled)."""
    sources = sorted(PHOTOS.glob("*.jpg"))
    if not sources:
        sys.exit(f"no photos in {PHOTOS}: the benchmark reads ../shared/data beside the checkout")
    variants = [(src, flip, size) for size in sizes for flip in (False, True) for src in sources]
    paths = []
    for i in range(count):
        src, flip, size = variants[i % len(variants)]
        image = Image.open(src).convert("RGB").resize((size, size), Image.LANCZOS)
        if flip:
            image = image.transpose(Image.FLIP_LEFT_RIGHT)
        path = folder / f"{i:03d}-{src.stem}-{size}{'-flip' if flip else ''}.jpg"
        image.save(path, quality=92)
        paths.append(path)
    return paths


def run_once(photos: list[Path], backend: str, workers: int, scratch: Path, options: ReconstructOptions) -> dict:
    out = Path(tempfile.mkdtemp(prefix=f"{backend}{workers}-", dir=scratch)) / "out"
    if backend == "local":
        # joblib keeps loky's workers alive between batches of one process (imports done, the
        # template loaded); a Dask or Ray cluster starts afresh each run, and so does a user's
        # `lifelike batch`: every configuration starts cold
        from joblib.externals.loky import get_reusable_executor

        get_reusable_executor().shutdown(wait=True)
    report = run_batch(photos, out, options, workers=workers, backend=backend)
    busy = report.wall_seconds - report.startup_seconds
    jobs = sum(s.seconds for s in report.summaries)
    cpu = sum(s.cpu_seconds for s in report.summaries)
    return {
        "cpu_s_per_photo": cpu / len(photos),
        "wall_s": report.wall_seconds,
        "startup_s": report.startup_seconds,
        "busy_s": round(busy, 3),
        "job_s_sum": round(jobs, 3),
        "photos_per_min": 60.0 * len(photos) / busy,
        "photos_per_min_incl_start": 60.0 * len(photos) / report.wall_seconds,
        "overhead_s_per_photo": (busy * report.workers - jobs) / len(photos),
        "ok": report.ok,
        "failed": report.failed,
        "workers": report.workers,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--photos", type=int, default=24, help="photos in the set (default 24)")
    parser.add_argument("--workers", type=int, default=2, help="parallel workers of the multi-worker runs (default 2)")
    parser.add_argument("--backends", default="local,dask,ray", help="comma-separated, of local,dask,ray")
    parser.add_argument("--sizes", default=",".join(map(str, SIZES)), help="photo sizes in px, comma-separated")
    parser.add_argument("--stride", type=int, default=2, help="mesh stride of every photo (0 = the pipeline's default)")
    parser.add_argument("--repeats", type=int, default=1, help="runs per configuration; medians are reported")
    parser.add_argument("--json", help="write the results here")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    logging.getLogger().handlers[0].setLevel(logging.ERROR)  # Dask and Ray log at INFO on their own loggers

    backends = [b for b in args.backends.split(",") if b]
    configs = [("local", 1)] + [(b, args.workers) for b in backends]
    with tempfile.TemporaryDirectory(prefix="lifelike-bench-batch-") as scratch:
        folder = Path(scratch) / "photos"
        folder.mkdir()
        photos = make_photos(folder, args.photos, [int(v) for v in args.sizes.split(",")])
        options = ReconstructOptions(stride=args.stride or None)
        load_before = os.getloadavg()
        for backend in [b for b, _ in configs if b in MODULES and importlib.util.find_spec(MODULES[b]) is None]:
            print(f"skipping {backend}: pip install 'lifelike[{backend}]'", file=sys.stderr)
        configs = [(b, w) for b, w in configs if b not in MODULES or importlib.util.find_spec(MODULES[b]) is not None]
        # round-robin over the configurations, so that a change in the shared machine's load
        # between repeats falls on every configuration alike
        samples = {config: [] for config in configs}
        loads = {config: [] for config in configs}
        for repeat in range(args.repeats):
            for backend, workers in configs:
                sample = run_once(photos, backend, workers, Path(scratch), options)
                samples[backend, workers].append(sample)
                loads[backend, workers].append(os.getloadavg()[0])
                print(f"[{repeat + 1}/{args.repeats}] {backend} x{workers}: {sample['photos_per_min']:.1f} photos/min",
                      file=sys.stderr, flush=True)
        runs = []
        for (backend, workers), taken in samples.items():
            run = {key: median([s[key] for s in taken]) for key in taken[0]}
            run.update(backend=backend, workers=workers, load_avg_1min=round(median(loads[backend, workers]), 2))
            runs.append(run)

    base = next(r for r in runs if r["backend"] == "local" and r["workers"] == 1)["photos_per_min"]
    local_n = next((r for r in runs if r["backend"] == "local" and r["workers"] == args.workers), None)
    for run in runs:
        run["speedup"] = run["photos_per_min"] / base
        if local_n is not None:
            # the median of the rounds' own ratios: each round ran its configurations back to
            # back, under (nearly) the same load from the rest of the machine
            mine, theirs = samples[run["backend"], run["workers"]], samples["local", args.workers]
            run["vs_local_same_workers"] = median([a["photos_per_min"] / b["photos_per_min"]
                                                   for a, b in zip(mine, theirs)])
    targets = {}
    if local_n is not None:
        targets["local_2_workers_speedup>=1.7"] = bool(local_n["speedup"] >= 1.7)
    for run in runs:
        if run["backend"] != "local" and local_n is not None:
            targets[f"{run['backend']}_within_15%_of_local"] = bool(run["vs_local_same_workers"] >= 0.85)
        if run["workers"] > 1:
            targets[f"{run['backend']}_overhead<0.5s"] = bool(run["overhead_s_per_photo"] < 0.5)

    print_table(
        f"batch of {args.photos} photos of {args.sizes} px, stride {args.stride or 'default'} ({os.cpu_count()} CPUs, "
        f"load average before {load_before[0]:.1f})",
        ["backend", "workers", "photos/min", "incl. start", "speed-up", "vs local", "start s", "overhead s/photo",
         "CPU s/photo", "ok", "failed", "load"],
        [[r["backend"], r["workers"], r["photos_per_min"], r["photos_per_min_incl_start"], r["speedup"],
          r.get("vs_local_same_workers", float("nan")), r["startup_s"], r["overhead_s_per_photo"], r["cpu_s_per_photo"],
          int(r["ok"]), int(r["failed"]), r["load_avg_1min"]] for r in runs],
    )
    print_table("targets", ["target", "met"], [[k, v] for k, v in targets.items()])
    write_json(args.json, {"benchmark": "batch", "photos": args.photos, "sizes": args.sizes, "stride": args.stride,
                           "cpus": os.cpu_count(),
                           "load_avg_before": load_before, "runs": runs, "targets": targets})
    return 0


if __name__ == "__main__":
    sys.exit(main())
