"""The viewer in a real browser: playwright-core driving Debian's headless chromium.

Skipped with a message when chromium or node is absent, except under ``CI=true``, where the
browser test must run (``.ci/run`` installs chromium with apt-get before ``make test``).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from lifelike.viewer.report import write_report
from lifelike.viewer.server import ViewerServer

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = Path(__file__).resolve().parent / "browser_check.mjs"
ARTEFACTS = ROOT / ".artifacts" / "viewer"
CHROMIUM = os.environ.get("CHROMIUM", "/usr/bin/chromium")


def _need_browser() -> None:
    missing = [what for what, ok in (("chromium (apt-get install chromium)", Path(CHROMIUM).is_file()),
                                     ("node", shutil.which("node") is not None),
                                     ("node_modules/playwright-core (make js)", (ROOT / "node_modules" / "playwright-core").is_dir()))
               if not ok]
    if missing:
        message = "browser test needs " + ", ".join(missing)
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(message + " (CI=true: the browser test may not be skipped)")
        pytest.skip(message)


def _run(url: str, artefacts: Path, *extra: str) -> dict:
    artefacts.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(["node", str(SCRIPT), url, str(artefacts), *extra], cwd=ROOT, capture_output=True,
                          text=True, timeout=240, env={**os.environ, "CHROMIUM": CHROMIUM})
    assert done.returncode == 0, done.stderr[-3000:]
    (artefacts / "browser_report.json").write_text(done.stdout)  # what the browser saw, for a failing CI run
    report = json.loads(done.stdout)
    assert "exception" not in report, report["exception"]
    return report


def _pixels(path) -> np.ndarray:
    return np.asarray(Image.open(path).convert("RGB"), np.int16)


def _changed(a, b) -> float:
    """Fraction of pixels whose colour changed by more than 8 levels."""
    return float(np.mean(np.abs(_pixels(a) - _pixels(b)).max(axis=2) > 8))


def _report_for(outdir: Path) -> Path:
    """A report.html beside the GLB: pictures made here, an expressions contact sheet, partial stages."""
    grid = np.mgrid[0:240, 0:320]
    tiles = [np.stack([(grid[1] * k) % 256, grid[0], np.full_like(grid[0], 40 * k)], axis=-1) for k in range(1, 5)]
    Image.fromarray(np.concatenate(tiles, axis=1).astype(np.uint8)).save(outdir / "expressions.png")
    Image.fromarray(tiles[0].astype(np.uint8)).save(outdir / "landmarks.png")
    result = {"input": {"width": 320, "height": 240}, "mesh": {"vertices": 3721},
              "detail": {"nW": 3, "E_tot_coarse": 0.3, "E_tot": 0.29, "E_wri_coarse": 0.2, "E_wri": 0.18},
              "seconds": {"load": 0.1, "detail": 1.5}}
    return write_report(outdir, result, {"landmarks": Path("landmarks.png")})


@pytest.fixture(scope="module")
def browser_report(character, tmp_path_factory):
    """The viewer on ``character.glb`` (the head) with a ``face.glb`` beside it: the same face
    without the moustache, so the head / face toggle shows which one it loaded."""
    from tests.viewer.conftest import make_character

    _need_browser()
    empty = tmp_path_factory.mktemp("no_three")
    folder = tmp_path_factory.mktemp("with_face")
    shutil.copy(character.path, folder / "character.glb")
    face = make_character(tmp_path_factory.mktemp("face"), coarse=False, hair=False)
    shutil.copy(face.path, folder / "face.glb")
    page = _report_for(folder)
    with ViewerServer(folder, port=0) as server, ViewerServer(folder, port=0, three_dir=empty) as without_three:
        return _run(server.url, ARTEFACTS, without_three.url, "smile", str(page))


def test_page_loads_the_glb_without_console_errors(browser_report):
    assert browser_report["state"] == "ready", browser_report.get("message")
    assert browser_report["errors"] == []
    assert browser_report["failedRequests"] == []


def test_one_slider_per_blendshape_with_the_glb_names(browser_report, character):
    assert browser_report["sliders"] == list(character.names)
    assert browser_report["api"]["hairTargetNames"] == list(character.names)
    # "smile" is a target; "sing" is a mix of jawOpen + mouthFunnel + browInnerUp (thesis7 recipe);
    # "kiss" needs mouthPucker, which this rig lacks, so it has no button
    assert browser_report["presets"] == ["neutral", "sing", "smile"]
    from lifelike.rig.templates import thesis7_recipes

    sing = thesis7_recipes()["sing"]  # the packaged recipe (tuned by looking at renders)
    expected = {"smile": 0, **{k: sing[k] for k in ("jawOpen", "mouthFunnel", "browInnerUp")}}
    assert browser_report["singWeights"] == expected
    assert browser_report["rowsHidden"] == {"row-hair": False, "row-coarse": False, "section-presets": False}


def test_moving_a_slider_changes_the_rendered_pixels(browser_report):
    shots = browser_report["shots"]
    assert browser_report["weights"]["smile"] == 1
    moved = _changed(shots["neutral"], shots["slider"])
    assert moved > 0.002, moved
    # the change is around the mouth (lower half of the face), not everywhere
    diff = np.abs(_pixels(shots["neutral"]) - _pixels(shots["slider"])).max(axis=2) > 8
    rows = np.flatnonzero(diff.any(axis=1))
    assert rows.mean() > diff.shape[0] * 0.5
    assert _changed(shots["neutral"], shots["neutral_again"]) < 0.001  # the neutral preset undoes it


def test_toggles_and_light_change_the_picture(browser_report):
    shots = browser_report["shots"]
    for other in ("slider_nohair", "wireframe", "coarse", "clay", "light", "orbit"):
        assert _changed(shots["slider"], shots[other]) > 0.002, other
    # the neutral picture has dark strand pixels that are gone without hair
    assert _changed(shots["slider"], shots["slider_nohair"]) < 0.05


def test_the_face_toggle_loads_face_glb_and_back_the_head(browser_report):
    toggle = browser_report["faceToggle"]
    assert toggle["face"] == {"state": "ready", "search": "?face=1", "checked": True, "hasHair": False}
    assert toggle["head"] == {"state": "ready", "search": "", "checked": False, "hasHair": True}
    shots = browser_report["shots"]
    assert _changed(shots["neutral"], shots["face"]) > 0.002  # no moustache on the face
    assert _changed(shots["neutral"], shots["head_again"]) < 0.001
    assert browser_report["errors"] == []


def test_hair_moves_with_the_slider_by_its_morph_deltas(browser_report, character):
    before = np.asarray(browser_report["hairBefore"]).reshape(-1, 3)
    after = np.asarray(browser_report["hairAfter"]).reshape(-1, 3)
    np.testing.assert_allclose(before, character.strand_points, atol=1e-6)
    expected = character.strand_deltas["smile"]
    assert np.linalg.norm(expected, axis=1).max() > 1e-3  # the smile moves the moustache millimetres
    np.testing.assert_allclose(after - before, expected, atol=1e-6)


def test_without_three_the_page_says_what_to_run(browser_report):
    missing = browser_report["missing"]
    assert missing["state"] == "error"
    assert "make js" in missing["message"] and "npm ci" in missing["message"]


def test_screenshot_is_kept_as_artefact(browser_report):
    page = ARTEFACTS / "page.png"
    assert page.is_file() and Image.open(page).size == (1100, 760)


def test_report_opens_offline_with_every_picture(browser_report):
    images = browser_report["reportImages"]
    assert [i["alt"] for i in images] == ["landmarks", "expressions contact sheet"]
    assert all(i["complete"] and i["width"] > 0 for i in images), images
    assert browser_report.get("reportRequests") is None  # nothing fetched from anywhere


@pytest.mark.slow
def test_real_reconstruction_with_its_rig(tmp_path):
    """A real photo through `reconstruct` (and, until the pipeline writes targets itself, the
    thesis-7 rig from the default template), viewed in the browser: the rig's names as sliders,
    a button for each of the 7 expressions, pixels that move with the smile."""
    from shared_data import PHOTOS, shared

    from lifelike.io.gltf import GltfTexture, read_glb, write_glb
    from lifelike.io.scene import CharacterExport
    from lifelike.io.units import export_transform
    from lifelike.outputs import write_outputs
    from lifelike.pictures import to_uint8
    from lifelike.pipeline import ReconstructOptions, reconstruct

    photo = shared(PHOTOS / "071.jpg")
    _need_browser()
    out = tmp_path / "out"
    # the stages the viewer shows (rig, hair on it); no wrinkles, which only cost time here
    character = reconstruct(photo, ReconstructOptions(stride=4, wrinkles=False, expressions="thesis7", head=False))
    write_outputs(character, out)
    scene = read_glb(out / "character.glb")
    if not scene.morph_targets:
        from lifelike.rig.templates import default_template
        from lifelike.rig.transfer import transfer_expressions

        rig = transfer_expressions(default_template("thesis7"), character.mesh, character.landmarks)
        write_glb(out / "character.glb", CharacterExport(
            character.mesh, transform=export_transform(character.landmarks),
            base_color=GltfTexture(image=to_uint8(character.photo.pixels), name="photo"), rig=rig))
        scene = read_glb(out / "character.glb")
    names = list(scene.morph_targets)
    target = next((n for n in ("smile", "mouthSmileLeft", "jawOpen") if n in names), names[0])
    page = out / "report.html"
    with ViewerServer(out, port=0) as server:
        report = _run(server.url, ARTEFACTS / "real", "", target, *([str(page)] if page.is_file() else []))
    assert report["state"] == "ready" and report["errors"] == [] and report["failedRequests"] == []
    assert report["sliders"][:len(names)] == names
    assert report["presets"] == ["neutral", "surprise", "kiss", "pain", "angry", "sing", "smile", "sad"]
    assert _changed(report["shots"]["neutral"], report["shots"]["slider"]) > 0.002
    assert scene.strands is not None and scene.strands.n_strands > 50  # 071 has a full beard
    if target in scene.strand_morph_targets:  # the beard follows the slider
        moved = np.subtract(report["hairAfter"], report["hairBefore"]).reshape(-1, 3)
        np.testing.assert_allclose(moved, scene.strand_morph_targets[target], atol=1e-6)
    if page.is_file():  # the pipeline's own report, offline
        assert report["reportImages"] and all(i["complete"] and i["width"] > 0 for i in report["reportImages"])
        assert report.get("reportRequests") is None
