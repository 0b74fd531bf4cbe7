"""Benchmark: performance capture on real footage and clips made from it (tracking, found frames,
asymmetric channels, speed).

Clips (none of them tuned on; all made here from shared data, nothing is written into the repo):

* ``shared``: the shared talking clip (../shared/data/video, 640x480 after its rotation flag, a
  hand-held pan between three people, CC BY 2.0 Aaron "tango" Tang);
* ``shared-flipped``: the same, mirrored left-right (an asymmetric channel must swap sides, not
  stay on one: JawLeft of one ~ JawRight of the other);
* ``shared-small``: the same scaled by 0.25 and pasted, drifting, into a grey 640x480 frame (faces
  ~45-60 px wide, the size of a group shot);
* ``group``: four to five shared CC0 portraits scaled to faces ~50 px, side by side on a wall,
  filmed by a drifting, zooming, jittering camera (:func:`lifelike.testing.video.group_clip`).

Per clip: the fraction of frames with the face found (and how: region / flow / search), segments,
tracking throughput at 640x480 (frames per wall second and per CPU second of this process,
median of ``--repeat`` runs), and, driving the default 52-shape ARKit head, the mean of each
asymmetric channel (jawLeft/Right, mouthLeft/Right; target <= 0.15 on footage where the performer
does not do them) and the largest channel means. Targets: found >= 90 % where every frame shows a
face >= 40 px (``group``), tracking >= 30 frames/s.

Writes ``--out DIR``: ``sheet.png`` (contact sheet: frames of every clip with the tracked
landmarks, credited), ``weights_<clip>.png`` (per-channel weight over time), ``preview_<clip>.png``
(performer | rig); ``--json PATH``.

    python benchmarks/performance_real.py [--out DIR] [--json PATH] [--step 1] [--repeat 1] [--no-capture]
        [--baseline-stride 1]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import PHOTOS, SHARED_DATA, print_table, write_json  # noqa: E402

from lifelike.video.preview import SHARED_CLIP_CREDIT  # noqa: E402
from lifelike.video.reader import VideoFrames, read_video  # noqa: E402
from lifelike.video.tracking import DETECTED, FLOW, REGION, track_landmarks  # noqa: E402

VIDEO = SHARED_DATA / "video" / "openmpf_new_face_video-90.mp4"
ASYMMETRIC = ("jawLeft", "jawRight", "mouthLeft", "mouthRight")
PORTRAITS = ("001.jpg", "016.jpg", "029.jpg", "044.jpg", "059.jpg")


def _frames(base: VideoFrames, pixels: np.ndarray, label: str) -> VideoFrames:
    return VideoFrames(pixels=np.ascontiguousarray(pixels), times=base.times, indices=base.indices, fps=base.fps,
                       rotation=base.rotation, path=label)


def small_faces(base: VideoFrames, scale: float = 0.25, seed: int = 0) -> np.ndarray:
    """Every frame scaled by ``scale`` and pasted, drifting slowly, into a grey frame of its size."""
    import cv2

    h, w = base.shape
    sw, sh = int(w * scale), int(h * scale)
    rng = np.random.default_rng(seed)
    phase = rng.uniform(0, 2 * np.pi, 2)
    out = np.full(base.pixels.shape, 120, np.uint8)
    for i, frame in enumerate(base.pixels):
        u = 2 * np.pi * i / max(base.n_frames, 1)
        x = int((w - sw) / 2 + 0.3 * (w - sw) * np.sin(u + phase[0]))
        y = int((h - sh) / 2 + 0.3 * (h - sh) * np.sin(2 * u + phase[1]))
        out[i, y : y + sh, x : x + sw] = cv2.resize(frame, (sw, sh), interpolation=cv2.INTER_AREA)
    return out


def group(frames: int, seed: int = 0) -> VideoFrames:
    from lifelike.face.landmarks import detect_landmarks
    from lifelike.io.images import load_photo
    from lifelike.testing.video import group_clip

    portraits = []
    for name in PORTRAITS:
        photo = load_photo(PHOTOS / name)
        portraits.append(((photo.pixels * 255 + 0.5).astype(np.uint8), detect_landmarks(photo).box))
    return group_clip(portraits, np.random.default_rng(seed), frames=frames)


def clips(step: int, group_frames: int) -> dict[str, tuple[VideoFrames, str | None]]:
    out = {}
    if VIDEO.is_file():
        base = read_video(VIDEO, step=step)
        out["shared"] = (base, SHARED_CLIP_CREDIT)
        out["shared-flipped"] = (_frames(base, base.pixels[:, :, ::-1], "shared clip, mirrored"), SHARED_CLIP_CREDIT)
        out["shared-small"] = (_frames(base, small_faces(base), "shared clip, faces x0.25"), SHARED_CLIP_CREDIT)
    if PHOTOS.is_dir():
        out["group"] = (group(group_frames), None)
    return out


def timed_tracking(frames: VideoFrames, repeat: int, baseline_stride: int | None = None):
    """Tracks with the default settings, their fps (wall, CPU: medians of ``repeat`` runs) and,
    with ``baseline_stride``, the fps and found fraction of that ``search_stride`` in runs
    alternating with the default's (whatever else runs then weighs on both alike; the default runs
    first, so the first run's start-up of the detector falls on it)."""
    settings = [{}] + ([{"search_stride": baseline_stride}] if baseline_stride else [])
    runs, found = [[] for _ in settings], [None for _ in settings]
    for _ in range(max(1, repeat)):
        for k, options in enumerate(settings):
            c0, t0 = time.process_time(), time.perf_counter()
            found[k] = track_landmarks(frames, **options)
            runs[k].append((time.perf_counter() - t0, time.process_time() - c0))
    fps = [(frames.n_frames / np.median([r[0] for r in v]), frames.n_frames / np.median([r[1] for r in v]))
           for v in runs]
    baseline = (*fps[1], float(found[1].tracked.mean())) if baseline_stride else None
    return found[0], fps[0], baseline


def plot_weights(path: Path, label: str, perf, names, credit: str | None) -> None:
    """Weight over time of the asymmetric channels and the 8 channels with the largest means, and
    the head's yaw and pitch."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lifelike.video.livelink import head_angles

    w = perf.weights
    index = {n: i for i, n in enumerate(names)}
    top = [names[j] for j in np.argsort(-w.mean(axis=0)) if names[j] not in ASYMMETRIC][:8]
    shown = [n for n in ASYMMETRIC if n in index] + top
    fig, axes = plt.subplots(len(shown) + 1, 1, figsize=(8, 0.9 * (len(shown) + 1)), sharex=True)
    for ax, name in zip(axes, shown):
        ax.plot(perf.times, w[:, index[name]], ".-", lw=0.8, ms=1.5, color="tab:red" if name in ASYMMETRIC else "k")
        ax.set_ylim(-0.05, 1.05)
        ax.set_ylabel(name, fontsize=6, rotation=0, ha="right")
        ax.tick_params(labelsize=5)
        ax.text(1.0, 0.8, f"mean {w[:, index[name]].mean():.2f}", transform=ax.transAxes, fontsize=6, ha="right")
    angles = np.degrees(head_angles(perf.head_rotations))
    axes[-1].plot(perf.times, angles[:, 0], lw=0.8, label="yaw")
    axes[-1].plot(perf.times, angles[:, 1], lw=0.8, label="pitch")
    axes[-1].set_ylabel("head deg", fontsize=6, rotation=0, ha="right")
    axes[-1].legend(fontsize=5)
    axes[-1].tick_params(labelsize=5)
    axes[-1].set_xlabel("seconds", fontsize=6)
    fig.suptitle(f"{label}: weights over time (default ARKit head)", fontsize=8)
    if credit:
        fig.text(0.5, 0.005, credit, ha="center", fontsize=6)
    fig.tight_layout(rect=(0.08, 0.02, 1, 0.97))
    fig.savefig(path, dpi=100)
    plt.close(fig)


def contact_sheet(path: Path, cases: dict, per_clip: int = 4) -> None:
    """Frames of every clip (spread over the clip) with the tracked landmarks: green = region,
    blue = search, orange = flow; a red cross where the face was not found."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = {REGION: "lime", DETECTED: "deepskyblue", FLOW: "orange"}
    fig, axes = plt.subplots(len(cases), per_clip, figsize=(2.4 * per_clip, 2.0 * len(cases)), squeeze=False)
    for row, (label, (frames, tracks, _)) in enumerate(cases.items()):
        picks = np.linspace(0, frames.n_frames - 1, per_clip + 2)[1:-1].astype(int)
        for col, i in enumerate(picks):
            ax = axes[row, col]
            ax.imshow(frames.pixels[i])
            if tracks.tracked[i]:
                p = tracks.points[i]
                ax.plot(p[:, 0], p[:, 1], ",", color=colours.get(int(tracks.source[i]), "w"))
            else:
                ax.plot([0, frames.shape[1]], [0, frames.shape[0]], "r-", lw=0.8)
            ax.set_title(f"{label} #{int(frames.indices[i])}", fontsize=6)
            ax.axis("off")
    credits = {c for _, (_, _, c) in cases.items() if c}
    fig.text(0.5, 0.005, "; ".join(sorted(credits)) + "; portraits: shared CC0 photos", ha="center", fontsize=6)
    fig.tight_layout(rect=(0, 0.02, 1, 1))
    fig.savefig(path, dpi=100)
    plt.close(fig)


def report(results: dict, args) -> None:
    """Print the tables."""
    rows = []
    for label, r in results.items():
        asym = r.get("asymmetric_means", {})
        rows.append([label, r["frames"], f"{r['face_px_median']:.0f}", f"{100 * r['found']:.1f}",
                     f"{r['region']}/{r['flow']}/{r['searched']}", r["segments"], f"{r['fps_wall']:.1f}",
                     f"{r['fps_cpu']:.1f}", max(asym.values()) if asym else "-",
                     ", ".join(f"{k} {v:.2f}" for k, v in list(r.get("top_means", {}).items())[:3]) or "-"])
    print_table("tracking and capture on real clips (default ARKit head)",
                ["clip", "frames", "face px", "found %", "region/flow/search", "segments", "fps wall", "fps CPU",
                 "max asym. mean (<= 0.15)", "largest means"], rows)
    if args.baseline_stride:
        print_table(f"tracking speed: default against search_stride={args.baseline_stride}, alternating runs",
                    ["clip", "found % (default / baseline)", "fps wall (default / baseline)",
                     "fps CPU (default / baseline)", "target fps wall >= 30"],
                    [[label, f"{100 * r['found']:.1f} / {100 * r['baseline_found']:.1f}",
                      f"{r['fps_wall']:.1f} / {r['baseline_fps_wall']:.1f}",
                      f"{r['fps_cpu']:.1f} / {r['baseline_fps_cpu']:.1f}", "met" if r["fps_wall"] >= 30 else "NOT met"]
                     for label, r in results.items()])
    if "shared-small" in results and "found_where_full_size_found" in results["shared-small"]:
        print(f"\nshared-small: face found in {100 * results['shared-small']['found_where_full_size_found']:.1f}% "
              "of the frames where it is found at full size")
    for label, r in results.items():
        if "asymmetric_means" in r:
            print(f"{label}: " + ", ".join(f"{k} {v:.3f}" for k, v in r["asymmetric_means"].items()))
    print(f"\nfigures in {args.out}/ (sheet.png, weights_<clip>.png, preview_<clip>.png); fps are medians of "
          f"{max(1, args.repeat)} run(s), CPU = this process's CPU seconds (all its threads)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=Path("benchmarks/out/performance_real"))
    parser.add_argument("--json", type=Path)
    parser.add_argument("--step", type=int, default=1, help="frame step on the shared clip")
    parser.add_argument("--group-frames", type=int, default=90)
    parser.add_argument("--repeat", type=int, default=1, help="tracking runs per clip (median fps)")
    parser.add_argument("--no-capture", action="store_true", help="tracking only")
    parser.add_argument("--baseline-stride", type=int, help="also time search_stride=N (1: every lost frame "
                        "searched), alternating with the default, for a comparison under the same load")
    parser.add_argument("--no-smooth", action="store_true", help="raw weights (no one-euro filter)")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    made = clips(args.step, args.group_frames)
    if not made:
        sys.exit("no shared data found beside the checkout (../shared/data)")
    template = rl = None
    if not args.no_capture:
        from lifelike.rig.templates import default_template
        from lifelike.video.performance import rig_landmarks

        template = default_template("arkit")
        rl = rig_landmarks(template)
    results, shown = {}, {}
    for label, (frames, credit) in made.items():
        tracks, (fps_wall, fps_cpu), baseline = timed_tracking(frames, args.repeat, args.baseline_stride)
        src = tracks.source
        found = float(tracks.tracked.mean())
        widths = np.ptp(tracks.points[tracks.tracked, :468, 0], axis=1)
        res = {"frames": frames.n_frames, "size": list(frames.shape), "found": found,
               "region": int((src == REGION).sum()), "flow": int((src == FLOW).sum()),
               "searched": int((src == DETECTED).sum()), "segments": int(tracks.segment.max() + 1),
               "longest_segment": int(tracks.segment_mask().sum()), "face_px_median": float(np.median(widths)),
               "fps_wall": fps_wall, "fps_cpu": fps_cpu}
        if baseline:
            res.update(baseline_fps_wall=baseline[0], baseline_fps_cpu=baseline[1], baseline_found=baseline[2])
        if not args.no_capture:
            from lifelike.video.performance import capture_performance
            from lifelike.video.preview import performance_sheet

            t0 = time.perf_counter()
            perf = capture_performance(tracks, template, rig_lm=rl, smooth=not args.no_smooth)
            res["capture_s"] = time.perf_counter() - t0
            names = list(template.names)
            means = perf.weights.mean(axis=0)
            res["solved_frames"] = int(perf.weights.shape[0])
            res["asymmetric_means"] = {n: float(means[names.index(n)]) for n in ASYMMETRIC}
            res["top_means"] = {names[j]: float(means[j]) for j in np.argsort(-means)[:6]}
            plot_weights(args.out / f"weights_{label}.png", label, perf, names, credit)
            performance_sheet(args.out / f"preview_{label}.png", frames, perf, template, credit=credit)
        results[label] = res
        shown[label] = (frames, tracks, credit)
    if "shared-small" in results and "shared" in results:
        full, small = shown["shared"][1].tracked, shown["shared-small"][1].tracked
        results["shared-small"]["found_where_full_size_found"] = float(small[full].mean())
    contact_sheet(args.out / "sheet.png", shown)

    report(results, args)
    write_json(args.json, results)


if __name__ == "__main__":
    main()
