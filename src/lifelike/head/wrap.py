"""Wrap the template head onto the reconstructed face (after Algorithm 3's alignment).

1. **Similarity**: Umeyama Procrustes of the template's 68 landmarks onto the photo's
   (:func:`lifelike.rig.geometry.similarity_procrustes`, Algorithm 3 "mesh aligning").
2. **Non-rigid registration** (a Laplacian non-rigid ICP on the welded skin): the displacement
   field ``D`` of the aligned template minimises

   ``lambda ||L D||^2 + w_l sum_l ||B_l D - r_l||^2 + sum_{i visible} w_i (D_iz - r_iz)^2 + eps ||D||^2``

   where ``L`` is the uniform graph Laplacian (so ``||L D||^2`` is a bending energy of the
   *displacement*, not of the shape: the template's own shape is kept where nothing pulls),
   ``B_l`` the barycentric rows of the 68 landmarks (x, y for all, z for the inner 51), and the
   data term pulls every template vertex that the camera sees inside the reconstructed face along
   the view ray onto the detailed depth map (the surface is a height field in an orthographic
   view, so the closest point along the ray is exact and cheap). ``eps`` keeps the far side at the
   template's aligned shape; the bending energy extrapolates the face's change smoothly over the
   back of the head, the ears and under the chin. ``lambda`` decreases over the ICP rounds
   (stiff first, then detailed). Each round is two sparse LU factorisations (``splu``: x and y share one).
3. **Open mouth**: when the photo's inner lips part, the template's own mouth shapes are posed
   to the photo's mouth landmarks first (:func:`fit_pose`) and the posed template is wrapped;
   the neutral head is the wrap's deformation moved onto the neutral template (:func:`unpose`,
   deformation transfer).
4. **Helpers**: each eyeball is moved rigidly so its cornea (its front along the head's forward) sits on the iris
   landmark (x, y) at the depth change of the surrounding eyelids; teeth and tongue move rigidly
   with the mean displacement of the lips and mouth cavity around them.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import cv2
import numpy as np
import scipy.sparse as sp
from scipy.ndimage import binary_erosion, map_coordinates
from scipy.sparse.linalg import splu
from scipy.spatial import cKDTree

from lifelike.face.landmarks import IBUG68
from lifelike.head.contour import ContourLines, contour_lines, contour_normals
from lifelike.head.pose import (LIDS, MOUTH_ROWS, deformation_gradients, fit_points, fit_pose, marched_similarity,
                                spatial_smooth, unpose)
from lifelike.head.template import HeadTemplate
from lifelike.io.units import eye_centres
from lifelike.render.raster import rasterize, vertex_normals
from lifelike.rig.geometry import vertex_adjacency
from lifelike.rig.smoothing import unfold
from lifelike.types import Landmarks, Mesh, PixelSurface

__all__ = ["WrapOptions", "WrapResult", "deformation_gradients", "fit_pose", "wrap_head", "welded"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class WrapOptions:
    """Parameters of :func:`wrap_head` (defaults measured in ``benchmarks/head_wrap.py``).

    Attributes
    ----------
    stiffness : tuple of float
        ``lambda`` per ICP round, relative to the data weight (1 per vertex).
    landmark_weight : float
        ``w_l`` per landmark coordinate. 8 (with ``margin_weight`` 8 and no spatial average), chosen
        on the odd-numbered frontal and three-quarter photos among 4 / 8 / 16 against margin 2 / 4 /
        8: reprojection median 1.05 -> 0.83 % IOD there (16: 0.72 %, but face stretch 1.95), 0.75 % on
        the even ones; ICT surface unchanged (0.877 %), worst stretch 1.73.
    landmarks : tuple of int
        The iBUG-68 landmarks that pull (x, y; z for those past the jaw line): jaw, brows, nose,
        the eye corners and the outer lips. (With the similarity fitted on the lids' and inner
        lips' socket and mouth points, outer-lip points other than the corners and midpoints
        stretched the lips 2-2.7x; without them, 1.73x at most on ICT faces.)
    margin_landmarks : tuple of int
        The lid and inner-lip landmarks, which pull (x, y) at their margins (``HeadTemplate.
        margin_triangle``) once the lids (and an open mouth) are posed (:func:`_align`). Pulled
        unposed, or at the socket's back wall, they folded the thin lids (300 and 200 flipped
        triangles on ICT faces).
    margin_weight : float
        ``w_l`` of the margin landmarks.
    marched : tuple of int
        The jaw-contour landmarks pulled as silhouette points (:mod:`lifelike.head.contour`): each
        ICP round, the point of its candidate line on the current head's occluding contour, not a
        fixed vertex (x, y; the jaw's depth never pulls).
    contour_weight : float
        ``w_l`` of the marched contour landmarks.
    group_weights : tuple of (tuple of int, float)
        ``w_l`` (x, y) of groups of the fixed landmarks in place of ``landmark_weight``: the brows
        (17-26) at 4. At 8 the inner brows and the nose bridge pulled apart to a face stretch of 2.05
        on an up-tilted photo (1.82 at 4); the reprojection rose 0.02-0.13 % IOD (frontal median 0.55
        -> 0.58), no photo crossed 1.5 %, the other photos' stretch unchanged.
    spatial_radius : float
        Radius (fraction of the face size) of a 3D Gaussian average of the fitted field
        (:func:`spatial_smooth`), 0 for none. With the lids posed and pulled at their margins the
        fit folds nothing without it (with weights 4 / 2: 0 flips, worst stretch 1.71 on ICT faces,
        1.76 on the 37 frontal photos), while 0.03 averaged the eye corners' and lids' landmark pull
        away (reprojection 1.12 -> 0.95 % IOD on the frontal photos without it, 4 -> 0 above 1.5 %).
    anchor : float
        ``eps``, the pull of every vertex toward the aligned template.
    erode : int
        Pixels of the face mask's rim that do not pull (the depth there is least reliable).
    min_facing : float
        A vertex pulls only if its normal faces the camera by at least this cosine. Pulled along
        the view ray, a steep vertex slides along the surface: 0.3 stretched the temples 2.4x.
    unfold_rounds : int
        Rounds of :func:`lifelike.rig.smoothing.unfold` on the result (local Laplacian relaxation
        of any fold the fit made).
    feature_margin : float
        Around the eyes, the lips and the nostrils (this fraction of the face size beyond their
        landmark contours) nothing pulls: the reconstructed surface is smooth there while the
        template has eyelids, lips and nostrils, and flattening them onto it folds them.
        Landmarks place those features instead.
    mouth_units : tuple of str
        Template blendshapes posed to the photo's mouth when it is open (:func:`fit_pose`).
    eye_units : tuple of str
        Template blendshapes posed to the photo's lids (fitted on the lid margins), always: the
        lids are too thin for the data term and their landmarks do not pull.
    open_mouth : float
        Gap between the inner lips (landmarks 62, 66), as a fraction of the face size, above which
        the mouth counts as open and is posed; a closed mouth is wrapped neutral (posing it would
        read a wide or full mouth as an expression).
    pose_radius : float
        Radius (fraction of the face size) over which the wrap's deformation gradient is averaged
        before it is moved from the posed template onto the neutral one (:func:`unpose`). With
        the lids posed, 0.015 left an ICT face's upper lids stretched 2.15x, 0.03 1.73x.
    """

    stiffness: tuple[float, ...] = (100.0, 30.0, 10.0)
    landmark_weight: float = 8.0
    anchor: float = 1e-3
    erode: int = 3
    min_facing: float = 0.5
    unfold_rounds: int = 60
    feature_margin: float = 0.03
    landmarks: tuple[int, ...] = tuple(range(36)) + (36, 39, 42, 45) + tuple(range(48, 60))
    spatial_radius: float = 0.0
    margin_landmarks: tuple[int, ...] = (37, 38, 40, 41, 43, 44, 46, 47) + tuple(range(60, 68))
    margin_weight: float = 8.0
    marched: tuple[int, ...] = tuple(range(17))
    group_weights: tuple = ((tuple(range(17, 27)), 4.0),)
    contour_weight: float = 8.0
    mouth_units: tuple[str, ...] = ("jawOpen", "mouthSmileLeft", "mouthSmileRight", "mouthStretchLeft",
                                    "mouthStretchRight", "mouthUpperUpLeft", "mouthUpperUpRight",
                                    "mouthLowerDownLeft", "mouthLowerDownRight", "mouthFunnel", "mouthPucker")
    open_mouth: float = 0.015
    eye_units: tuple[str, ...] = ("eyeBlinkLeft", "eyeBlinkRight", "eyeWideLeft", "eyeWideRight", "eyeSquintLeft",
                                  "eyeSquintRight")
    pose_radius: float = 0.03


@dataclass(frozen=True)
class WrapResult:
    """The wrapped head in image space.

    Attributes
    ----------
    mesh : Mesh
        The template's topology and UVs, vertices in image space (pixels, y down, z away); the
        neutral head (the photo's lid and mouth pose taken off).
    aligned : (N, 3) float64
        The template after the similarity only (the rest the rig's correction starts from).
    scale : float
    rotation : (3, 3) float64
    translation : (3,) float64
        ``aligned = scale * rotation @ template + translation``.
    landmarks : (68, 3) float64
        The template's landmarks on the wrapped head in the photo's pose (``posed``), the marched
        contour ones at their silhouette points.
    pulled : (N,) bool
        Vertices the data term pulled onto the detailed surface in the last round.
    seconds : float
    posed : (N, 3) float64
        The wrapped head in the photo's lid and mouth pose (what the camera saw: the bake reads colours
        and detail with it); ``mesh`` is this minus the pose, the neutral head.
    pose : dict of str -> float
        Weights of the template's lid blendshapes fitted to the photo, and its mouth's when open.
    """

    mesh: Mesh
    aligned: np.ndarray
    scale: float
    rotation: np.ndarray
    translation: np.ndarray
    landmarks: np.ndarray
    pulled: np.ndarray
    seconds: float
    posed: np.ndarray | None = None
    pose: dict = field(default_factory=dict)


def welded(template: HeadTemplate, vertices: np.ndarray) -> np.ndarray:
    """(n_welded, 3): one position per welded vertex (seam duplicates coincide)."""
    out = np.zeros((template.n_welded, 3))
    out[template.weld] = vertices
    return out


def _landmark_rows(template: HeadTemplate, margins: bool = False) -> sp.csr_matrix:
    """(68, n_welded) barycentric rows of the landmarks on the welded mesh (``margins``: the lids
    and inner lips at their margins, :func:`fit_points`)."""
    tri, bary = fit_points(template) if margins else (template.landmark_triangle, template.landmark_barycentric)
    corners = template.weld[template.mesh.triangles[tri]]
    rows = np.repeat(np.arange(68), 3)
    return sp.csr_matrix((bary.ravel(), (rows, corners.ravel())), shape=(68, template.n_welded))


def _feature_mask(points68: np.ndarray, shape: tuple[int, int], margin: float) -> np.ndarray:
    """(h, w) bool: the convex hulls of each eye, the lips and the nostrils, grown by ``margin`` px."""
    out = np.zeros(shape, np.uint8)
    for group in (range(36, 42), range(42, 48), range(48, 60), range(31, 36)):
        hull = cv2.convexHull(np.round(points68[list(group), :2]).astype(np.int32))
        cv2.fillConvexPoly(out, hull, 1)
    r = max(int(round(margin)), 0)
    if r:
        out = cv2.dilate(out, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
    return out.astype(bool)


def _vertex_areas(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(n,) one third of the area of the triangles around each vertex."""
    area = 0.5 * np.linalg.norm(np.cross(vertices[triangles[:, 1]] - vertices[triangles[:, 0]],
                                         vertices[triangles[:, 2]] - vertices[triangles[:, 0]]), axis=1)
    return np.bincount(triangles.ravel(), np.repeat(area / 3, 3), minlength=len(vertices))


def _sample(image: np.ndarray, xy: np.ndarray, order: int = 1) -> np.ndarray:
    return map_coordinates(image, [xy[:, 1], xy[:, 0]], order=order, mode="nearest")


def _visible(vertices: np.ndarray, triangles: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(n,) bool: vertices not hidden by the mesh itself from the orthographic camera."""
    h, w = shape
    frags = rasterize(vertices, triangles, w, h, cull_backfaces=True)
    xy = np.rint(vertices[:, :2]).astype(np.int64)
    inside = (xy[:, 0] >= 0) & (xy[:, 0] < w) & (xy[:, 1] >= 0) & (xy[:, 1] < h)
    front = np.full(len(vertices), np.inf)
    front[inside] = frags.depth[xy[inside, 1], xy[inside, 0]]
    span = np.ptp(vertices[:, 2])
    return inside & (vertices[:, 2] <= front + 0.01 * span)


def wrap_head(template: HeadTemplate, surface: PixelSurface, landmarks: Landmarks,
              options: WrapOptions = WrapOptions()) -> WrapResult:
    """Wrap the template head onto a detailed face surface (see the module docstring).

    Parameters
    ----------
    template : HeadTemplate
    surface : PixelSurface
        The detailed face: ``depth (h, w)``, ``mask (h, w)`` in image space.
    landmarks : Landmarks
        478 MediaPipe points of the same face (iris centres included).
    options : WrapOptions

    Returns
    -------
    WrapResult
    """
    start = time.perf_counter()
    target68 = landmarks.points[IBUG68]
    lines = contour_lines(template) if options.marched else None
    s, rot, t, offsets, pose = _align(template, target68, landmarks.face_size, options, lines)
    aligned = s * template.mesh.vertices @ rot.T + t
    rest = welded(template, aligned + s * offsets @ rot.T)
    tri_w = template.weld[template.mesh.triangles]
    skin_w = np.zeros(template.n_welded, bool)
    skin_w[template.weld[template.part == 0]] = True
    skin_tris = tri_w[skin_w[tri_w[:, 0]]]
    system = _wrap_system(template, rest, skin_w, skin_tris, target68, options, lines)
    disp, pulled = _register(system, rest, skin_w, skin_tris, surface, target68, landmarks.face_size, options)
    disp[~skin_w] = 0.0
    if options.spatial_radius > 0:
        disp = spatial_smooth(rest, disp, skin_w, options.spatial_radius * landmarks.face_size)
    disp, folds = unfold(rest, disp, skin_tris, system.adjacency, rounds=options.unfold_rounds)
    if folds:
        logger.warning("head wrap: %d skin triangles still folded after unfolding", folds)
    disp = _helpers(template, rest, disp, skin_w, landmarks, rot[:, 2])
    posed_w = rest + disp
    posed = posed_w[template.weld]
    if pose:
        neutral = unpose(rest, posed_w, welded(template, aligned), skin_w, skin_tris,
                          options.pose_radius * landmarks.face_size)[template.weld]
    else:
        neutral = posed
    mesh = Mesh(neutral, template.mesh.triangles, uv=template.mesh.uv)
    fitted = np.einsum("kj,kjd->kd", template.landmark_barycentric, posed[template.mesh.triangles[template.landmark_triangle]])
    if system.lines is not None:  # the marched contour landmarks where they pulled: their silhouette points
        pick = list(options.marched)
        fitted[pick] = system.lines.march(posed_w, contour_normals(target68))[pick] @ posed_w
    seconds = time.perf_counter() - start
    logger.info("wrapped the head: %d vertices, %d pulled onto the face, %.2f s", len(posed), pulled.sum(), seconds)
    return WrapResult(mesh=mesh, aligned=aligned, scale=float(s), rotation=rot, translation=t, landmarks=fitted,
                      pulled=pulled[template.weld], seconds=seconds, posed=posed, pose=pose)


def _align(template: HeadTemplate, target68: np.ndarray, face_size: float, options: WrapOptions,
           lines: ContourLines | None):
    """The similarity of the template onto the photo's 68 landmarks, with the template's lids
    posed to the photo's and its mouth too when the photo's is open (:func:`fit_pose`), the jaw
    contour marched to the template's silhouette (:func:`marched_similarity`).

    Returns ``s, rot, t``, the pose's offsets (N, 3) in template space (0 when nothing is posed)
    and the pose's weights by blendshape name.
    """
    gap = np.linalg.norm(target68[66, :2] - target68[62, :2]) / max(face_size, 1e-9)
    units, rows = tuple(options.eye_units), LIDS if options.eye_units else ()
    if options.mouth_units and gap > options.open_mouth:
        units, rows = units + tuple(options.mouth_units), rows + MOUTH_ROWS
        logger.info("open mouth (gap %.1f %% of the face): posed", 100 * gap)
    if not units:
        tri, bary = fit_points(template)
        points = np.einsum("lj,ljd->ld", bary, template.mesh.vertices[template.mesh.triangles[tri]])
        s, rot, t, _ = marched_similarity(template, points, template.mesh.vertices, target68, lines)
        return s, rot, t, np.zeros_like(template.mesh.vertices), {}
    weights, offsets, s, rot, t = fit_pose(template, target68, units, rows, lines=lines)
    pose = {u: float(w) for u, w in zip([u for u in units if u in template.names], weights)}
    logger.info("posed %s", ", ".join(f"{u} {w:.2f}" for u, w in pose.items() if w > 0.05) or "nothing")
    return s, rot, t, offsets, pose


@dataclass(frozen=True)
class _WrapSystem:
    """The parts of the registration's normal equations that do not change over the ICP rounds.

    ``bend`` is ``L^T L`` (area-weighted, skin only), ``landmark`` and ``landmark_rhs`` the
    landmark terms' matrices and right-hand sides per coordinate (x, y, z), ``area`` the relative
    vertex areas (the data term's weights), ``adjacency`` the skin's vertex graph, ``lines`` the
    marched contour landmarks' candidate lines on the welded mesh.
    """

    bend: sp.csc_matrix
    landmark: list
    landmark_rhs: list
    area: np.ndarray
    adjacency: sp.csr_matrix
    lines: ContourLines | None = None


def _wrap_system(template: HeadTemplate, rest: np.ndarray, skin_w: np.ndarray, skin_tris: np.ndarray,
                 target68: np.ndarray, options: WrapOptions, lines: ContourLines | None) -> _WrapSystem:
    adjacency = vertex_adjacency(skin_tris, template.n_welded)
    degree = np.asarray(adjacency.sum(axis=1)).ravel()
    lap = sp.identity(template.n_welded, format="csr") - sp.diags(1.0 / np.maximum(degree, 1)) @ adjacency
    # Area weights make both energies integrals over the surface, whatever the local density:
    # the uniform Laplacian scales as edge^2, so its rows are divided by the vertex area.
    area = _vertex_areas(rest, skin_tris)
    area = area / area[skin_w].mean()
    lap = sp.diags(skin_w / np.sqrt(np.maximum(area, 1e-6))) @ lap
    rows = _landmark_rows(template)
    use = np.zeros(68, bool)
    use[list(options.landmarks)] = True
    fixed = use.copy()
    fixed[list(options.marched)] = False  # pulled at their silhouette points, round by round
    scale = np.ones(68)
    for group, value in options.group_weights:  # x, y only
        scale[list(group)] = value / options.landmark_weight
    rows, plane = sp.diags(use.astype(float)) @ rows, sp.diags(fixed * scale) @ rows
    residual68 = target68 - rows @ rest
    inner = np.arange(68) >= 17  # the jaw contour is a silhouette: its depth is not the surface's
    weight = options.landmark_weight
    landmark = [rows.T @ plane * weight, rows.T @ plane * weight, rows[inner].T @ rows[inner] * weight]
    landmark_rhs = [plane.T @ residual68[:, 0] * weight, plane.T @ residual68[:, 1] * weight,
                    rows[inner].T @ residual68[inner, 2] * weight]
    if options.margin_landmarks:  # x, y only: the photo's lid and lip depth is not the margin's
        pick = np.zeros(68)
        pick[list(options.margin_landmarks)] = options.margin_weight
        margin = _landmark_rows(template, margins=True)
        residual = target68 - margin @ rest
        weighted = sp.diags(pick) @ margin
        for k in range(2):
            landmark[k] = landmark[k] + margin.T @ weighted
            landmark_rhs[k] = landmark_rhs[k] + weighted.T @ residual[:, k]
    lines = lines.welded(template.weld, template.n_welded) if lines is not None else None
    return _WrapSystem(bend=(lap.T @ lap).tocsc(), landmark=landmark, landmark_rhs=landmark_rhs, area=area,
                       adjacency=adjacency, lines=lines)


def _register(system: _WrapSystem, rest: np.ndarray, skin_w: np.ndarray, skin_tris: np.ndarray,
              surface: PixelSurface, target68: np.ndarray, face_size: float, options: WrapOptions):
    """The non-rigid ICP rounds (one per ``options.stiffness``): the displacement (n_welded, 3) of
    ``rest`` and the vertices the data term pulled in the last round."""
    mask = binary_erosion(surface.mask, iterations=options.erode) if options.erode else surface.mask
    mask = mask & ~_feature_mask(target68, surface.shape, options.feature_margin * face_size)
    depth = np.where(surface.mask, np.nan_to_num(surface.depth, nan=0.0), 0.0)
    n_welded = len(rest)
    eye = sp.identity(n_welded, format="csc") * options.anchor
    # helpers are solved rigidly after the fit: keep them out of the system (pure anchor rows)
    freeze = sp.diags((~skin_w).astype(float)) * 1.0
    lm, lm_rhs = system.landmark, system.landmark_rhs
    disp = np.zeros((n_welded, 3))
    pulled = np.zeros(n_welded, bool)
    h, w = surface.shape
    for stiffness in options.stiffness:
        current = rest + disp
        normals = vertex_normals(current, skin_tris)
        xy = current[:, :2]
        inside = (xy[:, 0] >= 0) & (xy[:, 0] <= w - 1) & (xy[:, 1] >= 0) & (xy[:, 1] <= h - 1)
        on_face = np.zeros(len(current), bool)
        on_face[inside] = _sample(mask.astype(np.float32), xy[inside], order=0) > 0.5
        pulled = skin_w & on_face & (-normals[:, 2] >= options.min_facing) & _visible(current, skin_tris, (h, w))
        target_z = np.zeros(len(current))
        target_z[pulled] = _sample(depth, xy[pulled]) - rest[pulled, 2]
        weight = pulled * system.area
        data = sp.diags(weight)
        new = np.empty_like(disp)
        # x and y share their matrix (the same landmark rows): one factorisation for both
        lm_xy, rhs_xy = _marched_terms(system, current, rest, target68, options)
        solve_xy = splu((stiffness * system.bend + lm[0] + lm_xy + eye + freeze).tocsc()).solve
        new[:, 0], new[:, 1] = solve_xy(lm_rhs[0] + rhs_xy[:, 0]), solve_xy(lm_rhs[1] + rhs_xy[:, 1])
        new[:, 2] = splu((stiffness * system.bend + lm[2] + eye + freeze + data).tocsc()).solve(
            lm_rhs[2] + weight * target_z)
        disp = new
    return disp, pulled


def _marched_terms(system: _WrapSystem, current: np.ndarray, rest: np.ndarray, target68: np.ndarray,
                   options: WrapOptions):
    """The marched contour landmarks' (x, y) normal-equation terms for this round: each landmark's
    point on ``current``'s occluding contour (:meth:`ContourLines.march`) pulled onto the photo's
    landmark. Returns the (n, n) matrix and the (n, 2) right-hand side."""
    n = len(rest)
    if system.lines is None:
        return sp.csc_matrix((n, n)), np.zeros((n, 2))
    pick = np.asarray(options.marched)
    rows = system.lines.march(current, contour_normals(target68))[pick]
    residual = target68[pick, :2] - rows @ rest[:, :2]
    weight = options.contour_weight
    return (rows.T @ rows * weight).tocsc(), rows.T @ residual * weight


def _cornea(eye: np.ndarray, forward: np.ndarray) -> np.ndarray:
    """(3,) centre of the front tenth of an eyeball's vertices along the head's ``forward`` (the
    template's +z, in the photo's frame): the cornea, which the iris landmark sees. The tenth
    nearest the camera is the cornea only on a frontal head: on a head turned 50-70 degrees it is
    the eyeball's side, and putting that on the iris pushed the eye a radius across, out of its
    socket."""
    along = eye @ forward
    return eye[along >= along.max() - 0.1 * np.ptp(along)].mean(axis=0)


def _helpers(template: HeadTemplate, rest: np.ndarray, disp: np.ndarray, skin_w: np.ndarray,
             landmarks: Landmarks, forward: np.ndarray) -> np.ndarray:
    """Rigid moves of the eyes (onto the irises) and of the teeth and tongue (with the lips);
    ``forward``: the head's facing direction in the photo's frame (the similarity's rotation of
    the template's +z)."""
    part_w = np.zeros(template.n_welded, np.int64)
    part_w[template.weld] = template.part
    skin_idx = np.flatnonzero(skin_w)
    tree = cKDTree(rest[skin_idx])
    irises = sorted(eye_centres(landmarks.points), key=lambda p: p[0])
    eyes = sorted((1, 2), key=lambda p: rest[part_w == p, 0].mean())
    disp = disp.copy()
    for label in range(1, 6):
        members = np.flatnonzero(part_w == label)
        if not members.size:
            continue
        centre = rest[members].mean(axis=0)
        radius = np.linalg.norm(rest[members] - centre, axis=1).max()
        near = tree.query_ball_point(centre, 2.0 * radius)
        near = skin_idx[near] if len(near) else skin_idx[tree.query(centre, k=20)[1]]
        move = disp[near].mean(axis=0)
        if label in eyes:
            iris = irises[eyes.index(label)]
            move[:2] = iris[:2] - _cornea(rest[members], forward)[:2]
        disp[members] = move
    return disp
