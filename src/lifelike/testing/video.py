"""Synthetic video tracks with known answers, for the structure-from-motion tests and benchmark.

A known 3D face (an ICT-FaceKit identity, every PCA mode drawn from N(0, 1)) is sampled at ``n``
points on its face area, moved by random head rotations and translations, deformed by mild
expressions in most frames and strong ones in a fraction (the "overreacted" frames), projected by a
scaled-orthographic camera, with Gaussian pixel noise and randomly missing dense tracks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from lifelike.testing.faces import IctModel, sample_identity

__all__ = ["SyntheticSequence", "synthetic_sequence", "IMAGE_FROM_ICT", "performance_weights", "render_performance",
           "PERFORMANCE_TRACKS", "group_clip"]

#: ICT (y up, face toward +z) -> image-space orientation (y down, z away from the camera).
IMAGE_FROM_ICT = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class SyntheticSequence:
    """Tracks of a synthetic face video and their ground truth.

    Attributes
    ----------
    dense : (f, n, 2) float64
        Dense tracks (NaN where missing).
    landmarks : (f, 68, 2) float64
        iBUG-68 landmark tracks (never missing).
    truth : (n, 3) float64
        The rest shape at the dense points (image-space orientation, cm).
    truth_landmarks : (68, 3) float64
    template_landmarks : (68, 3) float64
        The *template's* rest landmarks (ICT's mean face, another identity).
    overreacted : (f,) bool
        Frames with strong expressions.
    rotations : (f, 3, 3) float64
        Head rotation of each frame.
    weights : (f, K) float64
        ICT expression weights of each frame.
    """

    dense: np.ndarray
    landmarks: np.ndarray
    truth: np.ndarray
    truth_landmarks: np.ndarray
    template_landmarks: np.ndarray
    overreacted: np.ndarray
    rotations: np.ndarray
    weights: np.ndarray


def _sample_surface(model: IctModel, n: int, rng: np.random.Generator):
    tri = model.face_triangles()
    v = model.neutral
    area = np.linalg.norm(np.cross(v[tri[:, 1]] - v[tri[:, 0]], v[tri[:, 2]] - v[tri[:, 0]]), axis=1)
    pick = rng.choice(tri.shape[0], size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    bary = np.stack([1 - s, s * (1 - r2), s * r2], axis=1)
    return tri[pick], bary


def synthetic_sequence(model: IctModel, rng: np.random.Generator, *, frames: int = 60, points: int = 20000,
                       overreacted: float = 0.2, missing: float = 0.05, noise: float = 1.0,
                       px_per_cm: float = 20.0, yaw: float = 30.0, pitch: float = 20.0, roll: float = 10.0,
                       mild: float = 0.1, strong: tuple[float, float] = (0.6, 1.0), min_strong: float = 1.0,
                       rotations: np.ndarray | None = None) -> SyntheticSequence:
    """Make a synthetic sequence (see the module docstring).

    Parameters
    ----------
    model : IctModel
    rng : numpy.random.Generator
    frames, points : int
        ``f`` frames of ``n`` dense tracks.
    overreacted : float
        Fraction of frames with 2-3 strong expressions (weights uniform in ``strong``, redrawn
        until some landmark moves by at least ``min_strong`` cm: a squint or a gaze shift at
        full weight moves the landmarks by 2-5 mm and is neither "overreacted" nor harmful).
    missing : float
        Fraction of dense entries removed at random.
    noise : float
        Pixel noise standard deviation per coordinate.
    px_per_cm : float
        Camera scale (the face is about 15 cm wide).
    yaw, pitch, roll : float
        Head rotations are uniform in +-these (degrees).
    mild : float
        Other frames get 2 random expressions with weights uniform in [0, mild].
    rotations : (f, 3, 3) float, optional
        Use these head rotations instead (e.g. a rotation-only sequence without expressions).
    """
    identity = sample_identity(model, rng)
    tri, bary = _sample_surface(model, points, rng)

    def at_points(field):
        return np.einsum("nk,nkc->nc", bary, field[tri])

    base = at_points(identity) @ IMAGE_FROM_ICT
    lm_base = identity[model.landmarks68] @ IMAGE_FROM_ICT
    template = model.neutral[model.landmarks68] @ IMAGE_FROM_ICT
    k = model.expression_deltas.shape[0]
    strong_frames = np.zeros(frames, bool)
    strong_frames[rng.choice(frames, size=int(round(overreacted * frames)), replace=False)] = True
    if rotations is None:
        angles = rng.uniform(-1, 1, (frames, 3)) * np.radians([yaw, pitch, roll])
        rotations = Rotation.from_euler("yxz", angles).as_matrix()
    dense = np.empty((frames, points, 2))
    lms = np.empty((frames, 68, 2))
    centre = base.mean(axis=0)
    all_weights = np.zeros((frames, k))
    for i in range(frames):
        weights = all_weights[i]
        while strong_frames[i]:  # redraw until some landmark moves by min_strong cm
            weights[:] = 0
            pick = rng.choice(k, size=rng.integers(2, 4), replace=False)
            weights[pick] = rng.uniform(*strong, pick.size)
            moved = np.tensordot(weights, model.expression_deltas[:, model.landmarks68], axes=1)
            if np.linalg.norm(moved, axis=1).max() >= min_strong:
                break
        if not strong_frames[i] and mild > 0:
            weights[rng.choice(k, size=2, replace=False)] = rng.uniform(0, mild, 2)
        delta = np.tensordot(weights, model.expression_deltas, axes=1).astype(np.float64) @ IMAGE_FROM_ICT
        shape = np.concatenate([base + at_points(delta), lm_base + delta[model.landmarks68]]) - centre
        scale = px_per_cm * rng.uniform(0.85, 1.15)
        shift = rng.uniform(250, 450, 2)
        proj = scale * shape @ rotations[i][:2].T + shift
        proj += rng.normal(scale=noise, size=proj.shape)
        dense[i], lms[i] = proj[:points], proj[points:]
    dense[rng.random((frames, points)) < missing] = np.nan
    return SyntheticSequence(dense=dense, landmarks=lms, truth=base, truth_landmarks=lm_base,
                             template_landmarks=template, overreacted=strong_frames, rotations=rotations,
                             weights=all_weights)


#: Channels of each facial region's track in :func:`performance_weights` (pairs move together).
PERFORMANCE_TRACKS = (
    (("jawOpen",), ("mouthSmileLeft", "mouthSmileRight"), ("mouthPucker",), ("mouthFunnel",)),
    (("browInnerUp",), ("browDownLeft", "browDownRight")),
    (("eyeBlinkLeft", "eyeBlinkRight"),),
)


def performance_weights(names, frames: int, rng: np.random.Generator, *, fps: float = 30.0,
                        tracks=PERFORMANCE_TRACKS, peak: tuple[float, float] = (0.5, 0.9)) -> np.ndarray:
    """Known ARKit weights over time ``(frames, K)``, like a performance: per facial region (mouth,
    brows, eyes) a sequence of expression events, each a raised-cosine bump of 0.3-0.8 s with a
    peak uniform in ``peak``; events of one region follow each other with rests of 0.2-0.7 s (a
    mouth does not pucker and funnel at once, brows do not rise and frown at once), regions overlap
    freely; the first 0.4-0.6 s are neutral (a capture starts from the neutral face)."""
    k = len(names)
    w = np.zeros((frames, k))
    t = np.arange(frames) / fps
    index = {n: i for i, n in enumerate(names)}
    for groups in tracks:
        groups = [[index[c] for c in g if c in index] for g in groups]
        groups = [g for g in groups if g]
        if not groups:
            continue
        start = rng.uniform(0.4, 0.6)  # the performer starts neutral, as in a capture session
        order = list(rng.permutation(len(groups)))
        while start < t[-1]:
            group = groups[order.pop() if order else rng.integers(len(groups))]
            width = rng.uniform(0.3, 0.8)
            centre = start + width
            bump = np.where(np.abs(t - centre) < width, 0.5 * (1 + np.cos(np.pi * (t - centre) / width)), 0.0)
            amplitude = rng.uniform(*peak)
            for j in group:
                w[:, j] = np.maximum(w[:, j], amplitude * bump)
            start = centre + width + rng.uniform(0.2, 0.7)
    return w


def render_performance(template, weights: np.ndarray, rotations: np.ndarray | None = None, *,
                       width: int = 640, height: int = 480, fps: float = 30.0, face_fill: float = 0.8):
    """Render a Y-up template animated by ``weights (f, K)`` (and head ``rotations``, Y-up frame):
    a synthetic performer video, framed like a webcam (the template's landmark box fills
    ``face_fill`` of the height), Lambert shading of skin with brows, eyes and lips painted
    (:func:`~lifelike.video.render.face_colours`; they move with the vertices).

    Returns
    -------
    VideoFrames
    """
    from lifelike.video.reader import VideoFrames  # noqa: PLC0415
    from lifelike.video.render import face_colours, framing, render_frontal  # noqa: PLC0415

    rest = template.rest.vertices
    deltas = np.asarray(template.deltas, np.float64)
    frame = framing(template.landmarks if template.landmarks is not None else rest, width, height, fill=face_fill)
    centre = rest.mean(axis=0)
    colours = face_colours(rest, template.landmarks) if template.landmarks is not None else None
    frames = []
    for i in range(weights.shape[0]):
        v = rest + np.tensordot(weights[i], deltas, axes=1)
        if rotations is not None:
            v = (v - centre) @ rotations[i].T + centre
        frames.append(render_frontal(v, template.rest.triangles, frame, colours))
    f = len(frames)
    return VideoFrames(pixels=np.stack(frames), times=np.arange(f) / fps, indices=np.arange(f, dtype=np.int64),
                       fps=fps, path="synthetic performance")


def group_clip(portraits, rng: np.random.Generator, *, frames: int = 60, width: int = 640, height: int = 480,
               face_px: float = 50.0, fps: float = 30.0, pan_px: float = 25.0):
    """A hand-held group shot made from portraits: small faces (a test clip for the tracker).

    Each portrait ``(image (h, w, 3) uint8, box (4,) x0 y0 x1 y1 of its face)`` is scaled so its
    face box is ``face_px`` wide (times 0.9-1.2 at random), a square of 2.6 face widths around it
    is pasted side by side on a grey wall (a row, the largest face in the middle), and the camera
    pans (sinusoid of ``pan_px``), zooms (+-4%) and jitters (0.7 px) frame by frame.

    Returns
    -------
    VideoFrames
        ``path`` is ``"group clip"``; the faces' boxes per frame are not returned (the tracker's
        job is to find them).
    """
    import cv2  # noqa: PLC0415

    from lifelike.video.reader import VideoFrames  # noqa: PLC0415

    tiles = []
    for image, box in portraits:
        box = np.asarray(box, np.float64)
        scale = face_px * rng.uniform(0.9, 1.2) / max(box[2] - box[0], 1.0)
        side = 2.6 * face_px / scale
        cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
        # crop a square (reflect-padded at the photo's border) and scale it down with area averaging
        pad = int(side)
        padded = cv2.copyMakeBorder(np.ascontiguousarray(image), pad, pad, pad, pad, cv2.BORDER_REFLECT)
        x0, y0 = int(round(cx - side / 2)) + pad, int(round(cy - side / 2)) + pad
        crop = padded[y0 : y0 + int(side), x0 : x0 + int(side)]
        n = max(8, int(round(side * scale)))
        tiles.append(cv2.resize(crop, (n, n), interpolation=cv2.INTER_AREA))
    gap = 6
    row = sum(t.shape[1] for t in tiles) + gap * (len(tiles) - 1)
    canvas = np.full((int(1.6 * height), max(int(1.6 * width), row + 2 * width // 3), 3), 118, np.uint8)
    canvas[:] = np.linspace(96, 140, canvas.shape[1])[None, :, None].astype(np.uint8)
    x = (canvas.shape[1] - row) // 2
    for t in tiles:
        y = (canvas.shape[0] - t.shape[0]) // 2 + int(rng.integers(-10, 11))
        canvas[y : y + t.shape[0], x : x + t.shape[1]] = t
        x += t.shape[1] + gap
    centre = np.array([canvas.shape[1] / 2, canvas.shape[0] / 2])
    phase = rng.uniform(0, 2 * np.pi, 3)
    out = np.empty((frames, height, width, 3), np.uint8)
    for i in range(frames):
        u = 2 * np.pi * i / max(frames, 1)
        zoom = 1.0 + 0.04 * np.sin(u + phase[2])
        shift = pan_px * np.array([np.sin(u + phase[0]), 0.5 * np.sin(2 * u + phase[1])]) + rng.normal(0, 0.7, 2)
        # the output pixel (u, v) shows canvas point centre + shift + ((u, v) - image centre) / zoom
        m = np.array([[1 / zoom, 0, 0], [0, 1 / zoom, 0]], np.float64)
        m[:, 2] = centre + shift - np.array([(width - 1) / 2, (height - 1) / 2]) / zoom
        out[i] = cv2.warpAffine(canvas, m, (width, height), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                borderMode=cv2.BORDER_REPLICATE)
    return VideoFrames(pixels=out, times=np.arange(frames) / fps, indices=np.arange(frames, dtype=np.int64), fps=fps,
                       path="group clip")
