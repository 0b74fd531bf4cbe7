"""video stage: a face's 3D rest shape from a monocular video and performance capture (thesis 4.4, 4.7).

Data flow: :func:`read_video` -> :func:`track_landmarks` -> :func:`select_neutral` ->
:func:`rest_shape_from_video` (dense flow, rigid factorisation, Delaunay mesh); and
:func:`capture_performance` (one-euro smoothed, :mod:`lifelike.video.smoothing`) -> :func:`write_live_link_csv`,
:func:`write_animation_glb`, :func:`write_animation_usd`,
:func:`performance_sheet`.
"""

from lifelike.video.animation import write_animation_glb, write_animation_usd
from lifelike.video.factorization import Factorization, factorize, measurement_matrix
from lifelike.video.livelink import LIVE_LINK_HEADER, write_live_link_csv
from lifelike.video.neutral import NeutralSelection, select_neutral
from lifelike.video.performance import Performance, RigLandmarks, capture_performance, rig_landmarks
from lifelike.video.preview import SHARED_CLIP_CREDIT, performance_sheet
from lifelike.video.reader import VideoFrames, read_video
from lifelike.video.sfm import VideoReconstruction, reconstruct_rest_shape, rest_shape_from_video
from lifelike.video.tracking import Tracks, track_landmarks

__all__ = [
    "VideoFrames",
    "read_video",
    "Tracks",
    "track_landmarks",
    "NeutralSelection",
    "select_neutral",
    "Factorization",
    "factorize",
    "measurement_matrix",
    "VideoReconstruction",
    "reconstruct_rest_shape",
    "rest_shape_from_video",
    "Performance",
    "RigLandmarks",
    "rig_landmarks",
    "capture_performance",
    "write_live_link_csv",
    "LIVE_LINK_HEADER",
    "write_animation_glb",
    "write_animation_usd",
    "performance_sheet",
    "SHARED_CLIP_CREDIT",
]
