"""Temporal smoothing of a captured performance: the one-euro filter (Casiez, Roussel and Vogel,
CHI 2012) on the blendshape weights and the head pose.

A first-order low-pass filter whose cutoff rises with the signal's speed,
``f_c = min_cutoff + beta |dx/dt|`` (the speed itself low-passed at ``d_cutoff``), smoothing factor
``alpha = 1 / (1 + 1 / (2 pi f_c dt))``: at rest it removes the detector's frame-to-frame jitter
(a low cutoff), in a fast move (a blink, a turn) the cutoff opens and the lag stays small. It runs
forward only (causal, as a live capture would) with each frame's own time step, and restarts
after a gap longer than ``max_gap_s`` (frames without a face). Parameters and how they were
chosen: docs/design/video.md, "Smoothing".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["OneEuro", "one_euro", "smooth_rotations", "WEIGHTS_FILTER", "POSE_FILTER"]


@dataclass(frozen=True)
class OneEuro:
    """One-euro filter parameters: ``min_cutoff`` and ``d_cutoff`` in Hz, ``beta`` in seconds per
    unit of the signal (a cutoff rise of ``beta`` Hz per unit/s of speed); ``max_gap_s``: a longer
    step between frames restarts the filter."""

    min_cutoff: float
    beta: float
    d_cutoff: float = 1.0
    max_gap_s: float = 0.5


#: Blendshape weights (unit: weight, 0..1).
WEIGHTS_FILTER = OneEuro(min_cutoff=3.0, beta=5.0)
#: Head pose (unit: radian of rotation vector).
POSE_FILTER = OneEuro(min_cutoff=1.0, beta=2.0)


def _alpha(cutoff, dt):
    return 1.0 / (1.0 + 1.0 / (2.0 * np.pi * cutoff * dt))


def one_euro(values: np.ndarray, times: np.ndarray, params: OneEuro) -> np.ndarray:
    """Filter ``values (f, d)`` sampled at ``times (f,)`` seconds, each column on its own.

    Returns
    -------
    (f, d) float64
        The filtered values (the first frame, and the first after a gap, are kept as they are).
    """
    x = np.asarray(values, np.float64)
    t = np.asarray(times, np.float64)
    out = np.empty_like(x)
    if x.shape[0] == 0:
        return out
    out[0], speed = x[0], np.zeros(x.shape[1:])
    for i in range(1, x.shape[0]):
        dt = t[i] - t[i - 1]
        if not dt > 0 or dt > params.max_gap_s:
            out[i], speed = x[i], np.zeros(x.shape[1:])
            continue
        speed = speed + _alpha(params.d_cutoff, dt) * ((x[i] - out[i - 1]) / dt - speed)
        a = _alpha(params.min_cutoff + params.beta * np.abs(speed), dt)
        out[i] = out[i - 1] + a * (x[i] - out[i - 1])
    return out


def smooth_rotations(rotations: np.ndarray, times: np.ndarray, params: OneEuro = POSE_FILTER) -> np.ndarray:
    """One-euro filter on head rotations ``(f, 3, 3)``: on their rotation vectors relative to the
    clip's mean rotation (continuous for turns well below 180 degrees)."""
    r = np.asarray(rotations, np.float64)
    if r.shape[0] < 2:
        return r.copy()
    rot = Rotation.from_matrix(r)
    mean = rot.mean()
    vectors = (mean.inv() * rot).as_rotvec()
    return (mean * Rotation.from_rotvec(one_euro(vectors, times, params))).as_matrix()
