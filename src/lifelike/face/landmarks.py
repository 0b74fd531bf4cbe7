"""Face landmarks: MediaPipe face mesh (478 points with iris) in full-resolution pixels.

The coarse-face dependency is ``mediapipe==0.10.21``, whose wheel ships the landmark and
detection models (nothing is downloaded). We use its legacy ``face_mesh`` solution in static-image
mode with refined landmarks (468 mesh points + 2 x 5 iris points) and its full-range face detector
for the confidence and for faces too small for the mesh solution's own short-range detector.

Chapters 3 and 4 of the thesis use iBUG-68 landmarks; :data:`IBUG68` maps them to MediaPipe
indices (how it was derived: see :data:`IBUG68`).
"""

from __future__ import annotations

import contextlib
import logging
import os

import numpy as np

from lifelike.errors import NoFaceError, UsageError
from lifelike.types import Landmarks, Photo

__all__ = [
    "detect_landmarks",
    "FaceFinder",
    "IBUG68",
    "NOSE_TIP",
    "NOSE_TOP",
    "LEFT_EYE_CENTER",
    "RIGHT_EYE_CENTER",
    "LEFT_UPPER_EYELID",
    "LEFT_LOWER_EYELID",
    "RIGHT_UPPER_EYELID",
    "RIGHT_LOWER_EYELID",
    "LEFT_BROW",
    "RIGHT_BROW",
    "N_LANDMARKS",
]

logger = logging.getLogger(__name__)

N_LANDMARKS = 478

# "Left" and "right" are the subject's, as in MediaPipe: the subject's left eye is on the image's
# right. iBUG-68 numbers the subject's right side first (jaw from the image's left).
#: Tip of the nose (hair roots of beard and moustache, Eq. (3.6)).
NOSE_TIP = 1
#: Top of the nose between the eyes (eyebrow roots, Eq. (3.6)).
NOSE_TOP = 168
#: Iris centres (eyelash roots, interocular distance).
RIGHT_EYE_CENTER = 468
LEFT_EYE_CENTER = 473
#: Eyelid contours, outer corner to inner corner.
RIGHT_UPPER_EYELID = np.array([33, 246, 161, 160, 159, 158, 157, 173, 133])
RIGHT_LOWER_EYELID = np.array([33, 7, 163, 144, 145, 153, 154, 155, 133])
LEFT_UPPER_EYELID = np.array([263, 466, 388, 387, 386, 385, 384, 398, 362])
LEFT_LOWER_EYELID = np.array([263, 249, 390, 373, 374, 380, 381, 382, 362])
#: Eyebrows, outer end to inner end along the upper edge, then back along the lower edge.
RIGHT_BROW = np.array([70, 63, 105, 66, 107, 55, 65, 52, 53, 46])
LEFT_BROW = np.array([300, 293, 334, 296, 336, 285, 295, 282, 283, 276])

#: MediaPipe index of each iBUG-68 landmark (0-based iBUG order).
#:
#: Derived by placing each iBUG definition on the MediaPipe topology (jaw contour points at the
#: iBUG spacing along the face oval from ear to ear, brow points along the upper brow edge, the
#: nose bridge down the midline, eye corners and lids at the iBUG lid thirds, lip corners and the
#: lip midline), then checked numerically: on renders of ICT-FaceKit faces, whose own iBUG-68
#: vertices are known, each mapped MediaPipe point lands within a few percent of the face size
#: of the ICT landmark (``tests/face/test_landmarks.py``).
IBUG68 = np.array(
    [
        # jaw 0-16 (subject's right ear -> chin -> left ear)
        127, 234, 93, 132, 58, 172, 136, 150, 152, 379, 365, 397, 288, 361, 323, 454, 356,
        # right brow 17-21, left brow 22-26 (outer -> inner, inner -> outer)
        70, 63, 105, 66, 107, 336, 296, 334, 293, 300,
        # nose bridge 27-30, lower nose 31-35
        168, 197, 5, 4, 98, 97, 2, 326, 327,
        # right eye 36-41, left eye 42-47
        33, 160, 158, 133, 153, 144, 362, 385, 387, 263, 373, 380,
        # outer lip 48-59, inner lip 60-67
        61, 40, 37, 0, 267, 270, 291, 321, 314, 17, 84, 91,
        78, 82, 13, 312, 308, 317, 14, 87,
    ],
    dtype=np.int64,
)

#: Faces narrower than this (pixels between the outer eye corners x 2.5) are refused.
MIN_FACE_PIXELS = 40
#: Refuse a face when more than this fraction of its landmarks lies outside the image.
MAX_OUTSIDE_FRACTION = 0.15


@contextlib.contextmanager
def _native_stderr_silenced():
    """MediaPipe's C++ side (absl/glog) writes INFO/WARNING lines to fd 2 before any Python
    logging exists; they are noise for users, so fd 2 points to /dev/null while it runs."""
    try:
        saved = os.dup(2)
    except OSError:  # no stderr at all (daemon): nothing to silence
        yield
        return
    try:
        with open(os.devnull, "wb") as devnull:
            os.dup2(devnull.fileno(), 2)
            yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def _quiet_mediapipe():
    # MediaPipe's C++ side logs to stderr through glog/absl unless told otherwise.
    os.environ.setdefault("GLOG_minloglevel", "2")
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")
    import mediapipe as mp  # noqa: PLC0415  (heavy import, only when landmarks are needed)

    return mp


class FaceFinder:
    """The project's one face detector, for photos and video frames: MediaPipe graphs kept open.

    :func:`detect_landmarks` (a photo) and :func:`lifelike.video.tracking.track_landmarks` (every
    frame of a clip) both find faces through this class, so a face one of them finds the other
    finds too. Three graphs, each built on first use: the face mesh for up to ``max_faces``
    faces on the whole image, the face mesh for one face on a crop, and the full-range detector.
    Building a graph costs ~0.2-0.4 s, one frame 5-15 ms: keep one finder for a whole clip.

    Use as a context manager: native stderr (fd 2) is silenced from entry to exit, because
    MediaPipe's C++ side and TFLite write INFO lines there from the graphs' own threads, also
    between calls; so nothing may be logged to stderr inside the ``with`` block.
    """

    def __init__(self, max_faces: int = 8, min_confidence: float = 0.5):
        self.max_faces, self.min_confidence = int(max_faces), float(min_confidence)
        self._stack = contextlib.ExitStack()
        self._graphs: dict[str, object] = {}

    def __enter__(self) -> "FaceFinder":
        self._stack.enter_context(_native_stderr_silenced())  # closed last: after every graph
        return self

    def __exit__(self, *exc) -> None:
        self._stack.close()
        self._graphs.clear()

    def _graph(self, kind: str):
        if kind not in self._graphs:
            mp = _quiet_mediapipe()
            if kind == "detector":
                graph = mp.solutions.face_detection.FaceDetection(model_selection=1, min_detection_confidence=0.3)
            else:
                graph = mp.solutions.face_mesh.FaceMesh(
                    static_image_mode=True, max_num_faces=self.max_faces if kind == "mesh" else 1,
                    refine_landmarks=True, min_detection_confidence=self.min_confidence)
            self._graphs[kind] = self._stack.enter_context(graph)
        return self._graphs[kind]

    def _process(self, kind: str, image: np.ndarray):
        return self._graph(kind).process(image)

    def mesh(self, image: np.ndarray, *, one: bool = False, offset=(0.0, 0.0)) -> list[np.ndarray]:
        """``(478, 3)`` landmarks of each face the mesh solution finds in ``image`` (uint8 RGB), in
        image space shifted by ``offset`` (x, y of the crop's corner in the full image)."""
        height, width = image.shape[:2]
        result = self._process("one" if one else "mesh", image)
        faces = []
        for face in result.multi_face_landmarks or []:
            normalised = np.array([(p.x, p.y, p.z) for p in face.landmark], dtype=np.float64)
            # MediaPipe's normalised coordinates put 0 at the image edge; ours put 0 at the first
            # pixel centre. Its z is scaled like x (by the image width).
            points = np.empty_like(normalised)
            points[:, 0] = normalised[:, 0] * width - 0.5 + offset[0]
            points[:, 1] = normalised[:, 1] * height - 0.5 + offset[1]
            points[:, 2] = normalised[:, 2] * width
            faces.append(points)
        return faces

    def detections(self, image: np.ndarray) -> list[tuple[float, np.ndarray]]:
        """Full-range detector: (score, box x0 y0 x1 y1 in pixels) per face."""
        height, width = image.shape[:2]
        result = self._process("detector", image)
        found = []
        for detection in result.detections or []:
            box = detection.location_data.relative_bounding_box
            x0, y0 = box.xmin * width, box.ymin * height
            found.append((float(detection.score[0]),
                          np.array([x0, y0, x0 + box.width * width, y0 + box.height * height])))
        return found

    def in_region(self, image: np.ndarray, box: np.ndarray, *, margin: float = 2.0) -> list[np.ndarray]:
        """The face inside a square crop of ``margin`` times the larger side of ``box`` (x0 y0 x1 y1),
        centred on it: a small face then fills the mesh solution's input (an upscaling), and the
        crop holds no other face. Empty list when the crop is degenerate or holds no face."""
        height, width = image.shape[:2]
        size = max(box[2] - box[0], box[3] - box[1]) * margin
        cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
        x0, y0 = int(max(0, cx - size / 2)), int(max(0, cy - size / 2))
        x1, y1 = int(min(width, cx + size / 2)), int(min(height, cy + size / 2))
        if x1 - x0 < 16 or y1 - y0 < 16:
            return []
        return self.mesh(np.ascontiguousarray(image[y0:y1, x0:x1]), one=True, offset=(x0, y0))

    def find(self, image: np.ndarray, tiles=(1, 2, 3, 4), *, every: bool = False) -> list[np.ndarray]:
        """The faces in ``image``: the mesh solution on the whole image, else (faces small in a
        large image) :meth:`on_detections` over ``tiles``. ``every``: both, merged (a group shot
        where the mesh's own detector sees only the nearest face; the choice among all of them
        needs them all)."""
        faces = self.mesh(image)
        if faces and not every:
            return faces
        for extra in self.on_detections(image, tiles):
            if not any(_iou(_points_box(extra), _points_box(p)) > 0.3 for p in faces):
                faces.append(extra)
        return faces[: self.max_faces]

    def on_detections(self, image: np.ndarray, tiles=(1, 2, 3, 4)) -> list[np.ndarray]:
        """Faces small in a large image: find them with the full-range detector on ever finer
        overlapping tiles (1x1 .. 4x4: it sees 192 px, so a face must fill a good part of its
        input), crop each detection with a margin and run the mesh there (:meth:`in_region`)."""
        height, width = image.shape[:2]
        boxes: list[np.ndarray] = []
        for n in tiles:
            size_y, size_x = height / n * 1.5, width / n * 1.5  # tiles overlap by half
            for ty in range(n):
                for tx in range(n):
                    cy, cx = (ty + 0.5) * height / n, (tx + 0.5) * width / n
                    y0, y1 = int(max(0, cy - size_y / 2)), int(min(height, cy + size_y / 2))
                    x0, x1 = int(max(0, cx - size_x / 2)), int(min(width, cx + size_x / 2))
                    for _, box in self.detections(np.ascontiguousarray(image[y0:y1, x0:x1])):
                        box = box + np.array([x0, y0, x0, y0])
                        if not any(_iou(box, b) > 0.3 for b in boxes):
                            boxes.append(box)
            if boxes:
                break
        faces = []
        for box in boxes:
            faces += self.in_region(image, box)
        return faces[: self.max_faces]

    def confidence(self, image: np.ndarray, box: np.ndarray) -> float:
        """Detector score of the detection that overlaps the landmark box most (0 if none)."""
        best = 0.0
        for score, det in self.detections(image):
            if _iou(box, det) > 0.2:
                best = max(best, score)
        if best == 0.0:  # a face the full-frame detector misses (small): score it on its own crop
            size = max(box[2] - box[0], box[3] - box[1]) * 2.0
            cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
            x0, y0 = int(max(0, cx - size / 2)), int(max(0, cy - size / 2))
            crop = np.ascontiguousarray(image[y0:int(cy + size / 2), x0:int(cx + size / 2)])
            shifted = box - np.array([x0, y0, x0, y0])
            best = max([score for score, det in self.detections(crop) if _iou(shifted, det) > 0.2], default=0.0)
        return float(best)


def detect_landmarks(photo: Photo, *, face: int = 0, max_faces: int = 8) -> Landmarks:
    """Detect the 478 MediaPipe landmarks of one face, in image space.

    Parameters
    ----------
    photo : Photo
        The decoded photo (any size: MediaPipe crops the face itself; coordinates come back in
        full-resolution pixels).
    face : int, optional
        Which face when there are several, by decreasing size (0 = the largest).
    max_faces : int, optional
        How many faces to look for.

    Returns
    -------
    Landmarks
        ``points`` (478, 3): x, y in pixels (pixel centres at integers), z in the same pixel
        units (MediaPipe's z scaled by the image width), smaller z closer to the camera.

    Raises
    ------
    NoFaceError
        No face, a face too small to measure, or one cut by the image border.
    UsageError
        ``face`` is not smaller than the number of faces found.
    """
    image = np.ascontiguousarray((np.clip(photo.pixels, 0, 1) * 255 + 0.5).astype(np.uint8))
    name = photo.path or "the photo"
    with FaceFinder(max_faces) as finder:  # nothing is logged inside: stderr is silenced there
        faces = finder.find(image)
        faces.sort(key=_box_area, reverse=True)
        points = faces[face] if 0 <= face < len(faces) else None
        unusable = None
        if points is not None:
            try:
                _check_usable(points, image.shape, name)
            except NoFaceError as error:
                unusable = error
            box = _points_box(points)
            confidence = 0.0 if unusable else finder.confidence(image, box)
    if not faces:
        raise NoFaceError(f"{name}: no face found; use a photo where one face is clearly visible")
    if len(faces) > 1:
        logger.warning("%s: %d faces found; using face %d (by decreasing size: the largest is 0)",
                       name, len(faces), face)
    if points is None:
        raise UsageError(f"{name}: face={face} asked for, but only {len(faces)} were found (0..{len(faces) - 1})",
                         parameters=("face",))
    if unusable is not None:
        raise unusable
    return Landmarks(points=points, box=box, confidence=confidence, face_index=face, n_faces=len(faces))


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    inter = np.clip(np.minimum(a[2:], b[2:]) - np.maximum(a[:2], b[:2]), 0, None).prod()
    union = np.prod(a[2:] - a[:2]) + np.prod(b[2:] - b[:2]) - inter
    return float(inter / union) if union > 0 else 0.0


def _points_box(points: np.ndarray) -> np.ndarray:
    return np.concatenate([points[:, :2].min(axis=0), points[:, :2].max(axis=0)])


def _box_area(points: np.ndarray) -> float:
    span = points[:, :2].max(axis=0) - points[:, :2].min(axis=0)
    return float(span[0] * span[1])


def _check_usable(points: np.ndarray, shape: tuple[int, ...], name: str) -> None:
    height, width = shape[:2]
    outside = (points[:, 0] < -0.5) | (points[:, 0] > width - 0.5) | (points[:, 1] < -0.5) | (points[:, 1] > height - 0.5)
    if outside.mean() > MAX_OUTSIDE_FRACTION:
        raise NoFaceError(
            f"{name}: the face is cut by the image border ({outside.mean():.0%} of it is outside); "
            "use a photo that shows the whole face"
        )
    face_width = float(np.ptp(points[:468, 0]))
    if face_width < MIN_FACE_PIXELS:
        raise NoFaceError(
            f"{name}: the face is only {face_width:.0f} px wide (at least {MIN_FACE_PIXELS} needed, "
            "ideally 300+); use a closer or larger photo"
        )
