"""The default template onto a real photo's dense mesh: the expressions must read as named."""

import numpy as np
import pytest

from lifelike.errors import MissingDependencyError
from lifelike.rig.geometry import triangle_flips
from lifelike.rig.templates import default_template
from lifelike.rig.transfer import ExpressionTransfer, write_expression_objs


@pytest.fixture(scope="module")
def photo_rig(tmp_path_factory, photo_paths):
    try:
        template = default_template("all", cache_dir=tmp_path_factory.mktemp("cache"))
    except MissingDependencyError as exc:
        pytest.skip(str(exc))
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


def test_contact_sheet(photo_rig, tmp_path):
    from PIL import Image

    from lifelike.rig.sheet import contact_sheet

    xfer, rig, _ = photo_rig
    names = ["surprise", "kiss", "smile"]
    idx = [rig.names.index(n) for n in names]
    path = contact_sheet(rig.rest.vertices, rig.rest.triangles, rig.deltas[idx], names, tmp_path / "s.png",
                         crop=xfer.landmarks)
    img = np.asarray(Image.open(path).convert("L"), float)
    assert img.shape[1] > img.shape[0] and img.std() > 10
