"""Benchmark: performance capture with known weights, and speed on the shared talking video.

1. The default template (anny head, 52 ARKit units) animated with known ARKit weights over time
   (smooth bumps on jawOpen, smiles, blinks, brows, pucker, funnel) and small head rotations,
   rendered with the project's rasteriser at 640x480, tracked by the landmark model like a video,
   solved on the same rig: weight MAE and per-channel correlation on the channels that move.
   Targets: MAE <= 0.1, correlation >= 0.9 on the moving channels.
   Columns: ``aligned`` (the default), ``no pose`` (the same without the detector's pose
   residuals: head turns then read as brow motion), ``projected`` (2D fit of pose and weights).
2. The rig turning its head through +-60 degrees of yaw and +-30 of pitch (a sweep and a faster
   nod, 90 frames), once neutral (target: every weight <= 0.1 at every frame) and once speaking
   (the same known weights as 1: correlation >= 0.9), for the default pose model (``wide``) and
   the near-frontal one (``near``), raw weights (``smooth=False``) and smoothed.
3. The shared clip (../shared/data/video): frames tracked per second at 640x480 and the fraction of
   frames with a tracked face, plus the weight solve's time (real-footage figures:
   ``benchmarks/performance_real.py``).

    python benchmarks/performance.py [--json PATH] [--frames 90] [--seeds 1] [--no-video] [--no-turning]
        [--turning-seeds 1] [--plot PNG]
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
from lifelike.testing.video import performance_weights, render_performance
from lifelike.video.tracking import track_landmarks

from _common import SHARED_DATA as SHARED  # noqa: E402  ($LIFELIKE_TEST_DATA or ../shared/data)
METHODS = {"aligned": {}, "no pose": {"pose_noise": None}, "projected": {"method": "projected"}}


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
    for label, options in METHODS.items():
        t1 = time.perf_counter()
        perf = capture_performance(tracks, template, rig_lm=rl, **options)
        t2 = time.perf_counter()
        est, tru = perf.weights, truth[perf.indices]
        moving = np.flatnonzero(tru.std(axis=0) > 0.05)
        corr = {template.names[j]: float(np.corrcoef(est[:, j], tru[:, j])[0, 1]) if est[:, j].std() > 0 else 0.0
                for j in moving}
        out[label] = {"mae": float(np.abs(est - tru).mean()), "mae_moving": float(np.abs(est - tru)[:, moving].mean()),
                      "correlation": corr, "solve_s": t2 - t1}
        if label == "aligned":
            out["curves"] = {"truth": tru[:, moving].tolist(), "recovered": est[:, moving].tolist(),
                             "names": [template.names[j] for j in moving]}
    return out


def turning_case(template, rl, frames: int, seed: int = 0, speaking_seeds=()) -> dict:
    """The rig turning +-60 yaw / +-30 pitch, neutral and speaking (see the module docstring);
    ``speaking_seeds``: more speaking performances (other known weights) on the same turn."""
    u = np.linspace(0, 1, frames)
    angles = np.stack([60 * np.sin(2 * np.pi * u), 30 * np.sin(4 * np.pi * u + 0.5)], 1)
    rotations = Rotation.from_euler("yx", angles, degrees=True).as_matrix()
    truth = performance_weights(template.names, frames, np.random.default_rng(seed))
    out = {"frames": frames, "seed": seed}
    scenes = [("neutral", np.zeros_like(truth)), ("speaking", truth)]
    scenes += [(f"speaking seed {s}", performance_weights(template.names, frames, np.random.default_rng(s)))
               for s in speaking_seeds]
    for label, weights in scenes:
        tracks = track_landmarks(render_performance(template, weights, rotations))
        out[label] = {"tracked": int(tracks.tracked.sum())}
        for model in ("wide", "near"):
            for smooth in (False, True):
                perf = capture_performance(tracks, template, rig_lm=rl, pose_model=model, smooth=smooth)
                est, tru = perf.weights, weights[perf.indices]
                key = f"{model}{' smoothed' if smooth else ''}"
                if label == "neutral":
                    top = np.argsort(-est.max(axis=0))[:3]
                    out[label][key] = {"max": float(est.max()), "frames_over_0.1": float((est.max(axis=1) > 0.1).mean()),
                                       "top": {template.names[j]: float(est[:, j].max()) for j in top}}
                else:
                    moving = np.flatnonzero(tru.std(axis=0) > 0.05)
                    corr = {template.names[j]: float(np.corrcoef(est[:, j], tru[:, j])[0, 1]) if est[:, j].std() > 0
                            else 0.0 for j in moving}
                    out[label][key] = {"correlation": corr, "min": min(corr.values()),
                                       "mae": float(np.abs(est - tru).mean())}
    return out


def plot_curves(cases, path: Path) -> None:
    """Truth vs recovered weight of every moving channel (default method), one column per seed."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    rows = max(len(c["curves"]["names"]) for c in cases)
    fig, axes = plt.subplots(rows, len(cases), figsize=(5 * len(cases), 1.3 * rows), squeeze=False, sharex=True)
    for col, c in enumerate(cases):
        cur = c["curves"]
        for row, name in enumerate(cur["names"]):
            ax = axes[row, col]
            ax.plot(np.asarray(cur["truth"])[:, row], "k", lw=1, label="truth")
            ax.plot(np.asarray(cur["recovered"])[:, row], "r", lw=1, label="recovered")
            ax.set_title(f"seed {c['seed']} {name}: r = {c['aligned']['correlation'][name]:.2f}", fontsize=7)
            ax.set_ylim(-0.05, 1.0)
            ax.tick_params(labelsize=6)
    axes[0, 0].legend(fontsize=6)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)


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
    parser.add_argument("--no-turning", action="store_true", help="skip the +-60 degree head-turn scenes")
    parser.add_argument("--turning-seeds", type=int, default=1,
                        help="speaking performances on the head turn (seed 0 and the next ones)")
    parser.add_argument("--plot", type=Path, help="PNG of truth vs recovered weights per moving channel")
    args = parser.parse_args()
    template = default_template("arkit")
    t0 = time.perf_counter()
    rl = rig_landmarks(template, cache=False)  # timed: always measured
    basis_s = time.perf_counter() - t0
    cases = [synthetic_case(template, rl, s, args.frames) for s in range(args.seeds)]
    print(f"synthetic performance on the default template ({args.frames} frames, 640x480; rig basis {basis_s:.1f} s)")
    for c in cases:
        print(f"seed {c['seed']}: tracked {c['tracked']}/{c['frames']} frames, tracking {c['track_fps']:.1f} frames/s")
        res = [c[m] for m in METHODS]
        print(f"  {'':<22}" + "".join(f"{m:>10}" for m in METHODS))
        print(f"  {'MAE (<= 0.1)':<22}" + "".join(f"{r['mae']:>10.3f}" for r in res))
        print(f"  {'MAE moving':<22}" + "".join(f"{r['mae_moving']:>10.3f}" for r in res))
        print(f"  {'solve s':<22}" + "".join(f"{r['solve_s']:>10.2f}" for r in res))
        for name in res[0]["correlation"]:
            print(f"  corr {name:<17}" + "".join(f"{r['correlation'][name]:>10.2f}" for r in res) + "  (>= 0.9)")
    if len(cases) > 1:
        print(f"over {len(cases)} seeds, correlation min / mean per channel (default method):")
        for name in sorted({n for c in cases for n in c["aligned"]["correlation"]}):
            vals = [c["aligned"]["correlation"][name] for c in cases if name in c["aligned"]["correlation"]]
            print(f"  {name:<22} {min(vals):>6.2f} {np.mean(vals):>6.2f}  ({len(vals)} seeds)")
    if args.plot:
        plot_curves(cases, args.plot)
    turning = None if args.no_turning else turning_case(template, rl, args.frames,
                                                           speaking_seeds=range(1, args.turning_seeds))
    if turning:
        print(f"\nrig turning +-60 yaw / +-30 pitch ({turning['frames']} frames; tracked "
              f"{turning['neutral']['tracked']} neutral, {turning['speaking']['tracked']} speaking)")
        keys = [k for k in turning["neutral"] if k != "tracked"]
        print(f"  {'':<28}" + "".join(f"{k:>15}" for k in keys))
        print(f"  {'neutral: max weight (<= 0.1)':<28}" + "".join(f"{turning['neutral'][k]['max']:>15.2f}" for k in keys))
        print(f"  {'neutral: frames > 0.1':<28}" + "".join(f"{turning['neutral'][k]['frames_over_0.1']:>15.2f}" for k in keys))
        print(f"  {'speaking: MAE':<28}" + "".join(f"{turning['speaking'][k]['mae']:>15.3f}" for k in keys))
        for scene in [k for k in turning if k.startswith("speaking")]:
            if scene != "speaking":
                print(f"  {scene}: MAE" + "".join(f"{turning[scene][k]['mae']:>15.3f}" for k in keys))
            for name in turning[scene][keys[0]]["correlation"]:
                print(f"  {'corr ' + name:<28}" + "".join(f"{turning[scene][k]['correlation'][name]:>15.2f}" for k in keys)
                      + "  (>= 0.9)")
    video = None if args.no_video else video_case(args.step)
    if video:
        print(f"\nshared clip: {video['frames']} frames {video['size'][1]}x{video['size'][0]}, tracking "
              f"{video['track_fps']:.1f} frames/s (target >= 10), read {video['read_fps']:.0f} frames/s, "
              f"{100 * video['tracked_fraction']:.1f}% of frames tracked, {video['segments']} face segments "
              f"(longest {video['longest_segment']} frames)")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"basis_s": basis_s, "synthetic": cases, "turning": turning, "video": video},
                                        indent=2))


if __name__ == "__main__":
    main()
