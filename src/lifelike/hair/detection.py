"""Hairs found in 2D, section 3.4 (Algorithm 2's first half): zones, ``M, O, H``, traces and roots."""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np
from scipy.spatial import cKDTree

from lifelike.types import FaceMasks, Landmarks

from .facial import FacialHair, facial_hair_regions, skin_reference
from .options import HairOptions
from .orientation import OrientationMaps, orientation_maps
from .realism import remove_wrinkle_blobs
from .tracing import orient_from_landmark, trace_hairs
from .zones import BEARD, MOUSTACHE, REGIONS, HairZones, hair_zones, region_anchor

__all__ = ["Detection", "detect_hairs", "labels_at", "work_pixels"]


@dataclass(frozen=True)
class Detection:
    """Hairs found in 2D (section 3.4): zones, ``M, O, H`` and the traces.

    Attributes
    ----------
    zones : HairZones
    maps : OrientationMaps
    hair : (hb, wb) bool
        ``H`` after the wrinkle-blob removal, working resolution.
    traces : tuple of (n_i, 2) float64
        Root first (Eq. 3.6), photo pixels.
    region : (T,) int64
        Zone of each trace (majority of its pixels; -1: none).
    traced_pixels : int
        Skeleton pixels in the traces (working resolution).
    facial_hair : FacialHair or None
        Which lower-face regions have hair (:func:`lifelike.hair.facial.facial_hair_regions`);
        ``zones`` already leaves the others out.
    """

    zones: HairZones
    maps: OrientationMaps
    hair: np.ndarray
    traces: tuple
    region: np.ndarray
    traced_pixels: int
    facial_hair: FacialHair | None = None

    def hair_mask(self, shape: tuple[int, int]) -> np.ndarray:
        """``H`` at the photo's resolution, ``(h, w) bool`` (e.g. the detail stage's ``hair_mask``)."""
        return self.maps.full_resolution(self.hair, shape)


def detect_hairs(pixels: np.ndarray, landmarks: Landmarks, masks: FaceMasks, *, options: HairOptions = HairOptions(),
                 wrinkle_mask: np.ndarray | None = None, lap=None, reuse: Detection | None = None) -> Detection:
    """Zones, orientation maps (Eqs. 3.1-3.4), wrinkle-blob removal (5.3), traces (3.5) and roots (3.6).

    Parameters
    ----------
    pixels : (h, w, 3) float
    landmarks, masks
    options : HairOptions
    wrinkle_mask : (h, w) bool, optional
    lap : callable, optional
        Called with a step name after each step (timing).
    reuse : Detection, optional
        An earlier detection of the same photo and options: its zones and ``M, O, H`` are kept
        (the Gabor bank is the stage's costliest step), only wrinkle removal and tracing rerun.

    Returns
    -------
    Detection
    """
    lap = lap or (lambda name: None)
    shape = pixels.shape[:2]
    face = landmarks.face_size
    if reuse is not None:
        zones, maps, facial = reuse.zones, reuse.maps, reuse.facial_hair
    else:
        zones = hair_zones(landmarks, masks, pixels=pixels, detect_glasses=options.detect_glasses)
        lap("zones")
        skin = masks.face & ~zones.region & ~zones.glasses
        maps = orientation_maps(pixels, zones.region, face_px=face, threshold=options.threshold,
                                reference=skin, threshold_factor=options.threshold_factor,
                                wavelengths=options.wavelengths, orientations=options.orientations,
                                reference_face_px=options.reference_face_px, ridge_ratio=options.ridge_ratio)
        lap("orientation")
        facial = None
    hair = maps.hair
    if wrinkle_mask is not None:
        wr = labels_at(np.asarray(wrinkle_mask, bool), maps, work_pixels(hair.shape)).reshape(hair.shape)
        hair = remove_wrinkle_blobs(hair, wr)
        lap("wrinkle_removal")
    work_paths = trace_hairs(hair, maps.orientation, max_turn_deg=options.max_turn_deg,
                             max_gap=options.join_gap_px, min_pixels=options.min_trace_px)
    traced_px = int(sum(p.shape[0] for p in work_paths))
    paths = [maps.to_photo(p) for p in work_paths]
    labels = zones.label
    region = np.array([np.bincount(labels[np.clip(np.round(p[:, 1]).astype(int), 0, shape[0] - 1),
                                          np.clip(np.round(p[:, 0]).astype(int), 0, shape[1] - 1)] + 1,
                                   minlength=len(REGIONS) + 1).argmax() - 1 for p in paths], np.int64)
    mids = np.array([p[p.shape[0] // 2] for p in paths]) if paths else np.zeros((0, 2))
    # Not hairs: traces longer than any facial hair (shading edges, the jaw's silhouette), and lone
    # traces with no other hair nearby (pores, moles and noise on bare skin).
    arc = np.array([np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)) for p in paths])
    region[arc > options.max_trace_fraction * face] = -1
    if len(paths) and options.min_neighbours > 0:
        tree = cKDTree(mids)
        near = np.array([len(n) - 1 for n in tree.query_ball_point(mids, options.isolation_radius * face)])
        region[near < options.min_neighbours] = -1
    if reuse is None and options.facial_regions:
        # Which lower-face regions have hair, from H's ridges less those of traces longer than
        # any facial hair (scalp strands over the face, a straw, a scarf's or a collar's edge);
        # no strand grows in the others.
        edges = np.zeros(shape, np.uint8)
        for p in (p for p, a in zip(paths, arc) if a > options.max_trace_fraction * face):
            cv2.polylines(edges, [np.round(p).astype(np.int32)], False, 1, max(1, int(round(2 * maps.scale))))
        traced = maps.full_resolution(hair, shape) & ~edges.astype(bool)
        facial = facial_hair_regions(pixels, landmarks, masks, zones.label, traced.astype(bool),
                                     skin_reference(landmarks, masks, ~zones.region & ~zones.glasses),
                                     maps.full_resolution(maps.orientation, shape))
        label = zones.label.copy()
        label[np.isin(label, (BEARD, MOUSTACHE)) & ~facial.allowed] = -1
        zones = replace(zones, label=label)
        if len(paths):
            at = np.clip(np.round(mids).astype(int), 0, [shape[1] - 1, shape[0] - 1])
            region[np.isin(region, (BEARD, MOUSTACHE)) & ~facial.allowed[at[:, 1], at[:, 0]]] = -1
    paths = orient_from_landmark(paths, region_anchor(landmarks, region, mids))
    lap("tracing")
    return Detection(zones=zones, maps=maps, hair=hair, traces=tuple(paths), region=region, traced_pixels=traced_px,
                     facial_hair=facial)


def work_pixels(shape: tuple[int, int]) -> np.ndarray:
    """``(h w, 2) float``: the ``(u, v)`` of every pixel of a working-resolution map, row by row."""
    rows, cols = np.indices(shape).reshape(2, -1)
    return np.stack([cols, rows], axis=1).astype(float)


def labels_at(labels: np.ndarray, maps: OrientationMaps, uv: np.ndarray) -> np.ndarray:
    """The photo-space zone labels under work-space points ``uv`` ``(n, 2)`` (nearest pixel)."""
    xy = np.clip(np.round(maps.to_photo(uv)).astype(int), 0, [labels.shape[1] - 1, labels.shape[0] - 1])
    return labels[xy[:, 1], xy[:, 0]]
