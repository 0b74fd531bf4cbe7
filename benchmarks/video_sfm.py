"""Benchmark: rest shape by structure from motion on synthetic tracks with known answers.

A known ICT-FaceKit identity (all 100 modes ~ N(0, 1)) sampled at N points, f frames of random head
rotations (yaw +-30, pitch +-20, roll +-10 degrees) and translations, 1 px noise, 20% of frames with
strong expressions (overreacted), mild expressions elsewhere, 5% of dense tracks missing. Reported:
rest-shape error after similarity Procrustes (mean point distance, % of face size), overreacted
frames caught, false rejections, seconds (selection + factorisation). Targets: error <= 2%,
caught >= 90%, < 5 s for 60 frames x 20k points.

Also measures the optical flow choice (OpenCV DIS vs Farneback) on known warps of a frame of the
shared clip: end-point error over the face and seconds per frame pair.

    python benchmarks/video_sfm.py [--json PATH] [--seeds 5] [--frames 60] [--points 20000]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from lifelike.testing.faces import load_ict
from lifelike.video.flow import optical_flow
from lifelike.video.neutral import select_neutral
from lifelike.video.procrustes import procrustes_error
from lifelike.video.sfm import reconstruct_rest_shape
from lifelike.testing.video import synthetic_sequence
from lifelike.video.tracking import Tracks

from _common import SHARED_DATA as SHARED  # noqa: E402  ($LIFELIKE_TEST_DATA or ../shared/data)


def sfm_case(model, seed: int, frames: int, points: int) -> dict:
    seq = synthetic_sequence(model, np.random.default_rng(seed), frames=frames, points=points)
    t0 = time.perf_counter()
    sel = select_neutral(Tracks.from_points(seq.landmarks), seq.template_landmarks)
    keep = np.flatnonzero(sel.neutral)
    ref = int(np.flatnonzero(keep == sel.reference)[0])
    rest = reconstruct_rest_shape(seq.dense[keep], seq.landmarks[keep], seq.template_landmarks, ref)
    seconds = time.perf_counter() - t0
    t1 = time.perf_counter()
    naive = reconstruct_rest_shape(seq.dense, seq.landmarks, seq.template_landmarks, sel.reference)
    naive_s = time.perf_counter() - t1
    return {
        "seed": seed,
        "error_pct": 100 * procrustes_error(rest.points, seq.truth),
        "error_all_frames_pct": 100 * procrustes_error(naive.points, seq.truth),
        "caught_pct": 100 * float((sel.overreacted & seq.overreacted).sum() / max(seq.overreacted.sum(), 1)),
        "false_rejections": int((sel.overreacted & ~seq.overreacted).sum()),
        "seconds": seconds,
        "seconds_all_frames": naive_s,
        "rms_px": rest.factorization.rms,
    }


def flow_case(method: str, image: np.ndarray, mask: np.ndarray, rng: np.random.Generator, amplitude: float) -> dict:
    import cv2

    h, w = image.shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    # A smooth known displacement: global shift + rotation-like shear + low-frequency waves.
    a = rng.uniform(-1, 1, 6)
    u = amplitude * (a[0] + 0.5 * np.sin(2 * np.pi * (yy / h * a[2] + a[3])))
    v = amplitude * (a[1] + 0.5 * np.cos(2 * np.pi * (xx / w * a[4] + a[5])))
    # second(x + flow(x)) = first(x): build second by inverse mapping (flow is smooth, so one
    # fixed-point step is enough at this amplitude).
    second = cv2.remap(image, xx - u, yy - v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    noisy = np.clip(second + rng.normal(0, 2.0, second.shape), 0, 255).astype(np.uint8)
    t0 = time.perf_counter()
    flow = optical_flow(image, noisy, method)
    seconds = time.perf_counter() - t0
    # ground truth of first->second at x: u(x + flow) ~ u(x) (smooth)
    epe = np.hypot(flow[..., 0] - u, flow[..., 1] - v)[mask]
    return {"method": method, "amplitude_px": amplitude, "epe_px": float(np.median(epe)),
            "epe_p95_px": float(np.percentile(epe, 95)), "seconds": seconds}


def flow_benchmark(seeds: int) -> list[dict]:
    video = SHARED / "video" / "openmpf_new_face_video-90.mp4"
    if not video.is_file():
        return []
    import cv2

    from lifelike.face.landmarks import detect_landmarks
    from lifelike.face.regions import face_masks
    from lifelike.video.reader import read_video

    frames = read_video(video, start=2.0, end=2.1)
    photo = frames.photo(0)
    mask = face_masks(detect_landmarks(photo), frames.shape).face
    gray = cv2.cvtColor(frames.pixels[0], cv2.COLOR_RGB2GRAY)
    rows = []
    for method in ("dis", "farneback"):
        for amplitude in (2.0, 6.0):
            cases = [flow_case(method, gray, mask, np.random.default_rng(s), amplitude) for s in range(seeds)]
            rows.append({k: (float(np.median([c[k] for c in cases])) if isinstance(cases[0][k], float) else cases[0][k])
                         for k in cases[0]})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", type=Path)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--points", type=int, default=20000)
    args = parser.parse_args()
    ict = SHARED / "ict-facekit" / "ict_facekit_light.npz"
    if not ict.is_file():
        raise SystemExit(f"ICT-FaceKit model not found at {ict}; this benchmark needs ../shared/data")
    model = load_ict(ict)
    cases = [sfm_case(model, seed, args.frames, args.points) for seed in range(args.seeds)]
    keys = ["error_pct", "error_all_frames_pct", "caught_pct", "false_rejections", "seconds", "seconds_all_frames", "rms_px"]
    median = {k: float(np.median([c[k] for c in cases])) for k in keys}
    worst = {"error_pct": max(c["error_pct"] for c in cases), "caught_pct": min(c["caught_pct"] for c in cases)}
    print(f"SfM rest shape, {args.frames} frames x {args.points} points, {args.seeds} seeds (median / worst)")
    print(f"{'seed':>4} {'error %':>8} {'no-reject %':>11} {'caught %':>9} {'false':>6} {'s':>6}")
    for c in cases:
        print(f"{c['seed']:>4} {c['error_pct']:>8.3f} {c['error_all_frames_pct']:>11.3f} {c['caught_pct']:>9.1f} "
              f"{c['false_rejections']:>6d} {c['seconds']:>6.2f}")
    print(f"median {median['error_pct']:.3f} % error (target <= 2), {median['caught_pct']:.1f} % caught "
          f"(target >= 90, worst {worst['caught_pct']:.1f}), {median['seconds']:.2f} s (target < 5)")
    flows = flow_benchmark(3)
    if flows:
        print("\noptical flow on known warps of a frame of the shared clip (face mask, 2 grey levels noise)")
        print(f"{'method':>10} {'amp px':>7} {'EPE px':>7} {'EPE95':>7} {'s/pair':>7}")
        for r in flows:
            print(f"{r['method']:>10} {r['amplitude_px']:>7.1f} {r['epe_px']:>7.3f} {r['epe_p95_px']:>7.3f} {r['seconds']:>7.3f}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"frames": args.frames, "points": args.points, "cases": cases,
                                         "median": median, "worst": worst, "flow": flows}, indent=2))


if __name__ == "__main__":
    main()
