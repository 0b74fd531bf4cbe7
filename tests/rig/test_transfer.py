"""The default template onto a real photo's dense mesh: the expressions must read as named."""

import numpy as np
import pytest

from lifelike.errors import MissingDependencyError
from lifelike.rig.geometry import triangle_flips
from lifelike.rig.templates import default_template
from lifelike.rig.transfer import ExpressionTransfer, write_expression_objs
from shared_data import missing


@pytest.fixture(scope="module")
def photo_rig(tmp_path_factory, photo_paths):
    try:
        template = default_template("all", cache_dir=tmp_path_factory.mktemp("cache"))
    except MissingDependencyError as exc:
        missing(str(exc))
    from lifelike.face.coarse import grid_mesh, pixel_surface
    from lifelike.face.landmarks import detect_landmarks
    from lifelike.face.regions import face_masks
    from lifelike.io.images import load_photo

    photo = load_photo(photo_paths["028"])
    lms = detect_landmarks(photo)
    surface = pixel_surface(lms, face_masks(lms, (photo.height, photo.width)), (photo.height, photo.width))
    mesh = grid_mesh(surface, stride=6)
    xfer = ExpressionTransfer(template, mesh, lms)
    return xfer, xfer.rig(), lms


def _mouth_corners(rig, lms, name):
    from lifelike.face.landmarks import IBUG68

    pts = lms.points[IBUG68]
    idx = [int(np.argmin(np.linalg.norm(rig.rest.vertices - pts[k], axis=1))) for k in (48, 54)]
    return rig.rest.vertices[idx], rig.deltas[rig.names.index(name)][idx]


def test_expressions_read_as_named(photo_rig):
    xfer, rig, lms = photo_rig
    from lifelike.face.landmarks import IBUG68

    pts = lms.points[IBUG68]
    eye_dist = np.linalg.norm(pts[42:48].mean(0) - pts[36:42].mean(0))
    near = lambda k: int(np.argmin(np.linalg.norm(rig.rest.vertices - pts[k], axis=1)))  # noqa: E731
    d = {n: rig.deltas[rig.names.index(n)].astype(np.float64) for n in rig.names}
    # Image space: y grows downward.
    corners, smile = _mouth_corners(rig, lms, "smile")
    assert smile[0, 1] < -0.03 * eye_dist and smile[1, 1] < -0.03 * eye_dist  # corners up
    assert smile[1, 0] - smile[0, 0] > 0.03 * eye_dist  # and apart
    _, kiss = _mouth_corners(rig, lms, "kiss")
    assert kiss[1, 0] - kiss[0, 0] < -0.05 * eye_dist  # corners together
    brows = [near(k) for k in (19, 24)]
    assert np.all(d["surprise"][brows, 1] < -0.03 * eye_dist)  # brows up
    assert np.all(d["angry"][brows, 1] > 0.01 * eye_dist)  # brows down
    chin = near(8)
    assert d["jawOpen"][chin, 1] > 0.2 * eye_dist  # the jaw drops
    # The jaw does not move the brows, the brows do not move the chin.
    assert np.abs(d["jawOpen"][brows]).max() < 0.02 * eye_dist
    assert np.abs(d["browInnerUp"][chin]).max() < 0.1 * np.abs(d["browInnerUp"][brows, 1]).max()


def test_no_folds_and_objs(photo_rig, tmp_path):
    xfer, rig, _ = photo_rig
    # The photo mesh is cut along the lip line and the unfolding fills every fold the mapping or
    # the template's own shapes make (its eyelids turn 80 of its triangles over): none is left.
    flips = {n: triangle_flips(rig.rest.vertices, rig.shape(n), rig.rest.triangles) for n in rig.names}
    assert not any(flips.values()), {n: v for n, v in flips.items() if v}
    # Without the unfolding the same shapes do fold: the test can fail.
    raw = xfer.apply_linear(xfer.template.deltas)
    assert sum(triangle_flips(rig.rest.vertices, rig.rest.vertices + raw[k], rig.rest.triangles)
               for k in range(len(rig.names))) > 0
    paths = write_expression_objs(rig, tmp_path, names=["smile", "kiss"])
    assert [p.name for p in paths] == ["neutral.obj", "smile.obj", "kiss.obj"]
    from lifelike.io.obj import read_obj

    back = read_obj(paths[1])
    assert np.allclose(back.vertices, rig.shape("smile"), atol=1e-3)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``(start, stop)`` of every run of True in a 1-D mask."""
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(np.int8), 0]))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))


@pytest.mark.parametrize("columns", [8, 2])
def test_contact_sheet_shows_each_shape_in_its_own_labelled_tile(photo_rig, tmp_path, columns):
    """Fig. 4.5: the neutral face, then each expression, one tile each row by row, its name above it."""
    from PIL import Image

    from lifelike.rig.sheet import contact_sheet

    xfer, rig, _ = photo_rig
    names = ["surprise", "kiss", "smile"]
    labels = ["neutral", *names]
    idx = [rig.names.index(n) for n in names]
    path = contact_sheet(rig.rest.vertices, rig.rest.triangles, rig.deltas[idx], names, tmp_path / "s.png",
                         crop=xfer.landmarks, columns=columns)
    grey = np.asarray(Image.open(path).convert("L"), float)
    ink = grey < 250  # the background and the space around a face are white
    per_row = min(columns, len(labels))
    bands = _runs(ink.any(axis=1))
    # Each row of tiles is a thin band of labels above a tall band of faces.
    assert len(bands) == 2 * -(-len(labels) // per_row)
    assert all(b - a < 20 for a, b in bands[0::2]) and all(b - a > 100 for a, b in bands[1::2])
    height = min(b - a for a, b in bands[1::2])
    tiles, widths, centres = [], [], []
    for (la, lb), (fa, fb) in zip(bands[0::2], bands[1::2]):
        faces = _runs(ink[fa:fb].any(axis=0))
        assert len(faces) == min(per_row, len(labels) - len(tiles))
        for ca, cb in faces:
            centre = (ca + cb) // 2
            text = np.flatnonzero(ink[la:lb, ca:cb].any(axis=0))
            assert text.size, "a tile without its label"
            assert abs((ca + text[0] + ca + text[-1]) / 2 - centre) < 0.1 * (cb - ca)  # the label is over its face
            assert ink[fa:fb, ca:cb].mean() > 0.3  # a shaded face fills its tile, not a speck
            widths.append(text[-1] - text[0])
            centres.append(centre)
            tiles.append(grey[fa:fa + height, centre - 60:centre + 60])
    assert len(tiles) == len(labels)
    # The tiles sit on a regular grid, framed alike (the neutral face fixes the framing).
    steps = np.diff(centres[:per_row])
    assert np.all(np.abs(steps - grey.shape[1] / per_row) < 0.05 * grey.shape[1] / per_row)
    # The labels are the shapes' names in order: their drawn widths rank as the names' lengths.
    assert np.array_equal(np.argsort(widths), np.argsort([len(label) for label in labels]))
    # Every expression changes the face, and no two expressions look alike.
    for i in range(len(tiles)):
        for j in range(i + 1, len(tiles)):
            assert np.abs(tiles[i] - tiles[j]).mean() > 3, (labels[i], labels[j])
