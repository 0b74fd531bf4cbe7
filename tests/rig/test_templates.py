import numpy as np
import pytest

from lifelike.errors import TemplateError
from lifelike.rig.templates import (default_template, select_expressions, template_from_arrays, template_from_obj,
                                    thesis7_recipes, with_mixes)
from lifelike.types import Mesh
from shared_data import missing


def _anny_or_skip(tmp_path_factory):
    from lifelike.errors import MissingDependencyError

    try:
        return default_template("arkit", cache_dir=tmp_path_factory.mktemp("cache"))
    except MissingDependencyError as exc:
        missing(str(exc))


@pytest.fixture(scope="module")
def anny(tmp_path_factory):
    return _anny_or_skip(tmp_path_factory)


def test_default_template_is_a_head_with_52_arkit_units(anny):
    assert len(anny.names) == 52 and "jawOpen" in anny.names and "mouthSmileLeft" in anny.names
    v = anny.rest.vertices
    assert 3000 < len(v) < 8000
    height = np.ptp(v[:, 1])
    assert 0.2 < height < 0.4  # metres: a head
    jaw = anny.deltas[anny.names.index("jawOpen")]
    assert np.linalg.norm(jaw, axis=1).max() > 0.005  # the jaw opens by centimetres
    # The chin goes down (Y up), nothing moves above the eyes.
    chin = np.argmax(np.linalg.norm(jaw, axis=1))
    assert jaw[chin, 1] < 0
    assert np.abs(jaw[v[:, 1] > anny.landmarks[17:27, 1].max()]).max() < 1e-4
    # Landmarks sit on the face: eyes above the mouth, nose tip in front.
    lm = anny.landmarks
    assert lm[36:48, 1].mean() > lm[48:68, 1].mean()
    assert lm[30, 2] > lm[:, 2].mean()


def test_cache_round_trip(anny, tmp_path):
    a = default_template("arkit", cache_dir=tmp_path)
    b = default_template("arkit", cache_dir=tmp_path)  # from the .npz
    assert list(tmp_path.glob("anny_head_*.npz"))
    assert a.names == b.names and np.array_equal(a.deltas, b.deltas) and np.array_equal(a.landmarks, b.landmarks)


def test_thesis7_mixes(anny):
    recipes = thesis7_recipes()
    assert list(recipes) == ["surprise", "kiss", "pain", "angry", "sing", "smile", "sad"]
    t7 = select_expressions(anny, "thesis7")
    assert t7.names == tuple(recipes)
    smile = t7.deltas[t7.names.index("smile")]
    expected = sum(w * anny.deltas[anny.names.index(u)] for u, w in recipes["smile"].items())
    assert np.allclose(smile, expected, atol=1e-6)
    assert len(select_expressions(anny, "all").names) == 59
    with pytest.raises(TemplateError):
        with_mixes(anny, {"bad": {"noSuchUnit": 1.0}})
    with pytest.raises(TemplateError):
        select_expressions(anny, "everything")


def test_obj_template_round_trip(tmp_path, ict_face):
    from lifelike.io.obj import write_obj

    v, t, d, lm = ict_face
    write_obj(tmp_path / "rest.obj", Mesh(v, t))
    paths = {}
    for k, name in enumerate(["a", "b"]):
        paths[name] = write_obj(tmp_path / f"{name}.obj", Mesh(v + d[k], t))
    tpl = template_from_obj(tmp_path / "rest.obj", paths, landmarks=v[lm])
    assert tpl.names == ("a", "b")
    assert np.allclose(tpl.deltas, d[:2], atol=1e-5)
    with pytest.raises(TemplateError):
        template_from_arrays(v, t, ["x"], d[:2], v[lm])


def test_obj_template_with_automatic_landmarks(tmp_path, ict):
    from lifelike.io.obj import write_obj

    write_obj(tmp_path / "rest.obj", Mesh(ict.neutral, ict.triangles))
    write_obj(tmp_path / "jawOpen.obj", Mesh(ict.neutral + ict.expression_deltas[26], ict.triangles))
    tpl = template_from_obj(tmp_path / "rest.obj", [tmp_path / "jawOpen.obj"])
    assert tpl.names == ("jawOpen",)
    inner = np.linalg.norm(tpl.landmarks - ict.neutral[ict.landmarks68], axis=1)[17:]
    assert np.median(inner) < 0.5  # cm


def _tetra_template(names, rng):
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    triangles = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return template_from_arrays(vertices, triangles, names, rng.normal(size=(len(names), 4, 3)), source="mine.glb")


def test_a_user_template_with_its_own_names_keeps_them_by_default():
    rng = np.random.default_rng(5)
    own = ["surprise", "blink", "grin", "frown", "pucker", "sneer"]
    template = _tetra_template(own, rng)
    chosen = select_expressions(template, "all")
    assert chosen.names == tuple(own) and np.array_equal(chosen.deltas, template.deltas)
    assert select_expressions(template, "arkit").names == tuple(own)
    with pytest.raises(TemplateError, match="needs"):
        select_expressions(template, "thesis7")  # asked for explicitly: the ARKit units must be there


def test_a_user_template_with_the_arkit_units_gets_the_thesis_mixes_but_keeps_its_own_names():
    rng = np.random.default_rng(6)
    recipes = thesis7_recipes()
    units = sorted({u for weights in recipes.values() for u in weights})
    template = _tetra_template([*units, "surprise"], rng)  # its own 'surprise' wins over the mix
    chosen = select_expressions(template, "all")
    assert chosen.names == (*units, "surprise", *[n for n in recipes if n != "surprise"])
    kiss = chosen.deltas[chosen.names.index("kiss")]
    expected = sum(np.float32(w) * template.deltas[units.index(u)] for u, w in recipes["kiss"].items())
    assert np.allclose(kiss, expected, atol=1e-6)
    assert np.array_equal(chosen.deltas[len(units)], template.deltas[-1])


def test_a_template_of_an_unknown_format_is_refused_without_naming_cli_flags(tmp_path):
    from lifelike.rig.templates import template_from_file

    with pytest.raises(TemplateError, match=r"must be \.glb, \.gltf or \.usd") as caught:
        template_from_file(tmp_path / "rig.obj")
    assert "--" not in str(caught.value)
