"""Benchmark: performance capture with known weights, and speed on the shared talking video (issue 6).

1. The default template (anny head, 52 ARKit units) animated with known ARKit weights over time
   (smooth bumps on jawOpen, smiles, blinks, brows, pucker, funnel) and small head rotations,
   rendered with the project's rasteriser at 640x480, tracked by the landmark model like a video,
   solved on the same rig: weight MAE and per-channel correlation on the channels that move.
   Targets: MAE <= 0.1, correlation >= 0.9 on the moving channels.
2. The shared clip (../shared/data/video): frames tracked per second at 640x480 and the fraction of
   frames with a tracked face (target >= 10 frames/s), plus the weight solve's time.

    python benchmarks/performance.py [--json PATH] [--frames 90] [--seeds 1] [--no-video]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from lifelike.rig.templates import default_template
from lifelike.video.performance import capture_performance, rig_landmarks
from lifelike.video.reader import read_video
from lifelike.video.synthetic import performance_weights, render_performance
from lifelike.video.tracking import track_landmarks

SHARED = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"


def synthetic_case(template, rl, seed: int, frames: int) -> dict:
    rng = np.random.default_rng(seed)
    truth = performance_weights(template.names, frames, rng)
    phase = rng.uniform(0, 2 * np.pi, 2)
    angles = np.stack([10 * np.sin(np.linspace(0, 6, frames) + phase[0]), 5 * np.cos(np.linspace(0, 4, frames) + phase[1])], 1)
    video = render_performance(template, truth, Rotation.from_euler("yx", angles, degrees=True).as_matrix())
    t0 = time.perf_counter()
    tracks = track_landmarks(video)
    t1 = time.perf_counter()
    out = {"seed": seed, "frames": frames, "tracked": int(tracks.tracked.sum()), "track_fps": frames / (t1 - t0)}
    for method in ("aligned", "projected"):
        t1 = time.perf_counter()
        perf = capture_performance(tracks, template, rig_lm=rl, method=method)
        t2 = time.perf_counter()
        est, tru = perf.weights, truth[perf.indices]
        moving = np.flatnonzero(tru.std(axis=0) > 0.05)
        corr = {template.names[j]: float(np.corrcoef(est[:, j], tru[:, j])[0, 1]) if est[:, j].std() > 0 else 0.0
                for j in moving}
        out[method] = {"mae": float(np.abs(est - tru).mean()), "mae_moving": float(np.abs(est - tru)[:, moving].mean()),
                       "correlation": corr, "solve_s": t2 - t1}
    return out


def video_case(step: int) -> dict | None:
    path = SHARED / "video" / "openmpf_new_face_video-90.mp4"
    if not path.is_file():
        return None
    t0 = time.perf_counter()
    frames = read_video(path, step=step)
    t1 = time.perf_counter()
    tracks = track_landmarks(frames)
    t2 = time.perf_counter()
    return {"frames": frames.n_frames, "size": list(frames.shape), "read_fps": frames.n_frames / (t1 - t0),
            "track_fps": frames.n_frames / (t2 - t1), "tracked_fraction": float(tracks.tracked.mean()),
            "longest_segment": int(tracks.segment_mask().sum()), "segments": int(tracks.segment.max() + 1)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", type=Path)
    parser.add_argument("--frames", type=int, default=90)
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--step", type=int, default=1, help="frame step on the shared clip")
    parser.add_argument("--no-video", action="store_true")
    args = parser.parse_args()
    template = default_template("arkit")
    t0 = time.perf_counter()
    rl = rig_landmarks(template)
    basis_s = time.perf_counter() - t0
    cases = [synthetic_case(template, rl, s, args.frames) for s in range(args.seeds)]
    print(f"synthetic performance on the default template ({args.frames} frames, 640x480; rig basis {basis_s:.1f} s)")
    for c in cases:
        print(f"seed {c['seed']}: tracked {c['tracked']}/{c['frames']} frames, tracking {c['track_fps']:.1f} frames/s")
        a, p = c["aligned"], c["projected"]
        print(f"  {'':<18} {'aligned':>9} {'projected':>9}")
        print(f"  {'MAE (<= 0.1)':<18} {a['mae']:>9.3f} {p['mae']:>9.3f}")
        print(f"  {'MAE moving':<18} {a['mae_moving']:>9.3f} {p['mae_moving']:>9.3f}")
        print(f"  {'solve s':<18} {a['solve_s']:>9.2f} {p['solve_s']:>9.2f}")
        for name in a["correlation"]:
            print(f"  corr {name:<13} {a['correlation'][name]:>9.2f} {p['correlation'][name]:>9.2f}  (>= 0.9)")
    video = None if args.no_video else video_case(args.step)
    if video:
        print(f"\nshared clip: {video['frames']} frames {video['size'][1]}x{video['size'][0]}, tracking "
              f"{video['track_fps']:.1f} frames/s (target >= 10), read {video['read_fps']:.0f} frames/s, "
              f"{100 * video['tracked_fraction']:.1f}% of frames tracked, {video['segments']} face segments "
              f"(longest {video['longest_segment']} frames)")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"basis_s": basis_s, "synthetic": cases, "video": video}, indent=2))


if __name__ == "__main__":
    main()
