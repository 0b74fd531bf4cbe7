"""Hyper-parameters of the hair stage (chapter 3, Algorithm 2), shared by detection and growth."""

from __future__ import annotations

from dataclasses import dataclass

from .orientation import WAVELENGTHS

__all__ = ["HairOptions"]


@dataclass(frozen=True)
class HairOptions:
    """Hyper-parameters of the hair stage (defaults: the thesis's, where it gives them).

    Attributes
    ----------
    threshold, threshold_factor : float
        ``tau`` of Eq. (3.4) is ``max(threshold, threshold_factor * median M on bare skin)``
        (the face minus every hair zone), V/S contrast units.
    wavelengths : tuple of float
        Gabor wavelengths at ``reference_face_px`` (section 3.4.1).
    orientations : int
        Gabor directions over 180 degrees.
    reference_face_px : float
        Face size (landmark box diagonal, px) at which the wavelengths apply; larger faces are
        analysed at ``reference_face_px / face`` scale (= wavelengths scaled with the face).
    ridge_ratio : float
        See :func:`lifelike.hair.orientation.orientation_maps`.
    max_turn_deg, join_gap_px : float
        Eq. (3.5)'s 10 degrees and the 3 px re-joining distance (working pixels).
    min_trace_px : int
        Shorter traces are noise.
    beard_groups, eyebrow_groups, eyelash_groups : int
        k-means groups: 70 beard+moustache, 10 per eyebrow, 4 eyelid lines (94 in all).
    elevation_deg : tuple of 4 floats
        Growth angle above the skin per region (beard, moustache, eyebrow, eyelash); eyebrows grow
        along the tangent (section 3.6.5).
    densify : bool
        Section 3.7.1.
    length_jitter, rotation_jitter_deg : float
        Eq. (3.16)'s ``lambda_l`` (relative) and ``lambda_r`` (degrees per axis).
    n_jobs : int
        joblib workers over groups (results do not depend on it).
    detect_glasses : bool
    width_px : float
        Root width ``w`` of a strand in working pixels (H is thinned to centre lines, so the
        width is not measured: at the reference face size a facial hair is about one pixel).
    lash_min_angle_deg : float
        Eyelash traces closer than this to the eyelid's direction are the lid's edge (dropped).
    lash_max_turn_deg : float
        Fitted lashes farther than this from the lash template's direction at their root are
        creases or frame edges (dropped).
    lash_slide : float
        How far (fraction of the lid) a detected lash's root may slide along the lid spline in
        the fit (section 3.6.5).
    lash_rows : bool
        Grow a full lash row on every lid from the lash template (:func:`lifelike.hair.lashes.lash_rows`),
        oriented and sized from the detected lashes where there are any.
    lash_min_evidence : float
        The rows grow only on the lids that show lashes: at least this share of the lid's part of
        the lash ring (its pixels nearest to that lid) must read as hair (real photos at 0.5-1 MP:
        0.08-0.25 over the whole ring, even where no single lash can be traced; a bare synthetic
        face: 0.001), so a hairless face stays hairless.
    lash_count, lash_length, lash_curl : (2,) float
        (upper, lower) lid: lashes per lid, template length in eye widths, curl ``g`` (negative:
        toward the top of the photo).
    lash_segments : int
        Segments of an eyelash strand in the output (lashes have no coil: fewer points suffice).
    max_trace_fraction : float
        Traces longer than this fraction of the face size are edges, not hairs.
    isolation_radius, min_neighbours : float, int
        A trace needs ``min_neighbours`` other traces within ``isolation_radius`` face sizes.
    facial_regions : bool
        Decide per lower-face region whether it has hair before tracing
        (:func:`lifelike.hair.facial.facial_hair_regions`); off, every beard-zone hair is traced.
    hanging_beard : bool
        Grow a beard that hangs below the beard zone to its silhouette in the photo
        (:func:`lifelike.hair.hanging.hanging_beard`).
    beard_added_fraction : float
        Where a beard's hairs could not be traced over much of its area, densification fills that
        area and may add up to this many strands per fitted one (few traces, a large area).
    """

    threshold: float = 0.015
    threshold_factor: float = 2.5
    wavelengths: tuple = WAVELENGTHS
    orientations: int = 18
    reference_face_px: float = 700.0
    ridge_ratio: float = 0.9
    max_turn_deg: float = 10.0
    join_gap_px: float = 3.0
    min_trace_px: int = 5
    beard_groups: int = 70
    eyebrow_groups: int = 10
    eyelash_groups: int = 4
    elevation_deg: tuple = (20.0, 15.0, 0.0, 50.0)
    densify: bool = True
    length_jitter: float = 0.05
    rotation_jitter_deg: float = 1.0
    n_jobs: int = 1
    detect_glasses: bool = True
    width_px: float = 1.0
    lash_min_angle_deg: float = 35.0
    lash_max_turn_deg: float = 45.0
    lash_slide: float = 0.2
    lash_rows: bool = True
    lash_min_evidence: float = 0.02
    lash_count: tuple = (120, 60)
    lash_length: tuple = (0.30, 0.12)
    lash_curl: tuple = (-0.6, 0.3)
    lash_segments: int = 10
    max_trace_fraction: float = 0.12
    isolation_radius: float = 0.04
    min_neighbours: int = 2
    facial_regions: bool = True
    beard_added_fraction: float = 3.0
    hanging_beard: bool = True
