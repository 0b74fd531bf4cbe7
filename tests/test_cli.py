"""The CLI end to end: outputs on a real photo, and a one-line error with its exit code (no
traceback, no output folder) for each class of bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import skimage.data

from gltf_validator import issues, validate_gltf
from lifelike.io.gltf import read_glb
from shared_data import missing
from usd_check import usd_problems

LIFELIKE = [sys.executable, "-m", "lifelike.cli"]


def run(*args, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([*LIFELIKE, *map(str, args)], capture_output=True, text=True, timeout=300, cwd=cwd)


@pytest.fixture(scope="module")
def small_photo(bearded_photo) -> Path:
    """The bearded face downscaled to 500 px (conftest): fast, still a real photo."""
    return bearded_photo


@pytest.fixture(scope="module")
def reconstructed(tmp_path_factory, small_photo) -> tuple[Path, subprocess.CompletedProcess]:
    out = tmp_path_factory.mktemp("run") / "out"
    done = run("reconstruct", small_photo, "-o", out, "--quiet", "--json")
    return out, done


def test_reconstruct_writes_every_output(reconstructed):
    out, done = reconstructed
    assert done.returncode == 0, done.stderr
    for name in ("character.glb", "character.usdz", "face.glb", "face.obj", "face.mtl", "head.png", "landmarks.png",
                 "lighting.png", "result.json", "maps/albedo.png", "maps/head_color.png", "maps/head_normal.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]  # no staging left
    result = json.loads((out / "result.json").read_text())
    assert result == json.loads(done.stdout)  # --json prints the same document
    assert result["schema"] == "lifelike.result/1"
    assert result["input"]["width"] == 500 and result["camera"]["model"] == "orthographic"
    assert len(result["landmarks"]["points_2d_px"]) == 478 and len(result["landmarks"]["points_3d_m"][0]) == 3
    assert np.asarray(result["lighting"]["sh_coefficients"]).shape == (3, 9)
    assert result["mesh"]["vertices"] > 10_000
    assert set(result["seconds"]) >= {"load", "landmarks", "dense_mesh", "lighting", "export"}
    # Metres with a 63 mm interocular distance.
    p = np.asarray(result["landmarks"]["points_3d_m"])
    assert np.linalg.norm(p[468] - p[473]) == pytest.approx(0.063, rel=1e-3)


def test_glb_is_valid_and_reloads_with_the_same_vertices(reconstructed):
    import pygltflib

    out, _ = reconstructed
    result = json.loads((out / "result.json").read_text())
    for name, vertices in (("character.glb", result["head"]["skin_vertices"]), ("face.glb", result["mesh"]["vertices"])):
        report = validate_gltf(out / name)
        assert issues(report, 0) == [], (name, issues(report, 0)[:3])
        gltf = pygltflib.GLTF2().load(str(out / name))
        assert gltf.accessors[gltf.meshes[0].primitives[0].attributes.POSITION].count == vertices, name


def test_output_face_only_writes_the_pixel_aligned_face_as_the_character(tmp_path, small_photo):
    out = tmp_path / "face-only"
    done = run("reconstruct", small_photo, "-o", out, "--quiet", "--output-face-only", "--no-hair", "--no-wrinkles",
               "--no-expressions")
    assert done.returncode == 0, done.stderr
    result = json.loads((out / "result.json").read_text())
    assert result["head"] is None and not (out / "face.glb").exists() and not (out / "head.png").exists()
    assert read_glb(out / "character.glb").mesh.n_vertices == result["mesh"]["vertices"]


def test_obj_has_the_same_vertex_count(reconstructed):
    out, _ = reconstructed
    text = (out / "face.obj").read_text()
    vertices = sum(1 for line in text.splitlines() if line.startswith("v "))
    assert vertices == json.loads((out / "result.json").read_text())["mesh"]["vertices"]


def test_non_empty_output_needs_force(reconstructed, small_photo):
    out, _ = reconstructed
    done = run("reconstruct", small_photo, "-o", out, "--quiet")
    assert done.returncode == 2 and "--force" in done.stderr and "Traceback" not in done.stderr


def _bad_inputs(folder: Path) -> dict[str, tuple[Path, int]]:
    (folder / "empty.jpg").write_bytes(b"")
    (folder / "text.jpg").write_text("not an image\n")
    cv2.imwrite(str(folder / "coffee.png"), skimage.data.coffee()[:, :, ::-1])
    return {
        "missing": (folder / "missing.jpg", 3),
        "empty": (folder / "empty.jpg", 3),
        "text": (folder / "text.jpg", 4),
        "no face": (folder / "coffee.png", 6),
    }


def test_bad_inputs_fail_cleanly(tmp_path):
    for label, (path, code) in _bad_inputs(tmp_path).items():
        out = tmp_path / f"out-{label.replace(' ', '_')}"
        done = run("reconstruct", path, "-o", out)
        assert done.returncode == code, (label, done.returncode, done.stderr)
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), (label, done.stderr)
        assert "Traceback" not in done.stderr
        assert not out.exists(), label
        assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], label


def test_help_lists_every_option():
    done = run("reconstruct", "--help")
    assert done.returncode == 0
    for option in ("--output", "--force", "--face", "--stride", "--quiet", "--json", "--seed"):
        assert option in done.stdout


def test_every_command_has_the_same_shape():
    from lifelike import cli
    from lifelike.batch.backends import BACKENDS
    from lifelike.pipeline import EXPRESSION_SETS, PRESETS

    assert tuple(cli.Preset) == PRESETS and tuple(cli.Expressions) == EXPRESSION_SETS
    assert tuple(cli.Backend) == BACKENDS and tuple(cli.Detail) == ("residual", "thesis")
    for command in ("reconstruct", "batch", "refine", "transfer", "animate", "demo", "view"):
        done = run(command, "--help")
        assert done.returncode == 0, command
        for option in ("--json", "--quiet", "-q", "--verbose", "-v", "Example"):
            assert option in done.stdout, (command, option)
        assert ("--dense-morphs" in done.stdout) == (command in ("reconstruct", "batch", "transfer")), command
    wide = {**os.environ, "COLUMNS": "300"}  # no wrapping inside a choice list
    for command, choices in (("reconstruct", (PRESETS, EXPRESSION_SETS, cli.Detail)), ("batch", (BACKENDS,)),
                             ("transfer", (EXPRESSION_SETS,)), ("refine", (cli.Detail,))):
        done = subprocess.run([*LIFELIKE, command, "--help"], capture_output=True, text=True, timeout=60, env=wide)
        for names in choices:
            assert "|".join(names) in done.stdout, (command, names)
    done = run("reconstruct", "photo.jpg", "-o", "out", "--preset", "quick")
    assert done.returncode == 2 and "quick" in done.stderr  # a choice, refused before anything runs
    assert "--install-completion" in run("--help").stdout


def test_transfer_with_a_user_template_of_its_own_names_works_by_default(tmp_path):
    from lifelike.errors import MissingDependencyError
    from lifelike.io.gltf import write_glb
    from lifelike.io.obj import write_obj
    from lifelike.io.scene import CharacterExport, MorphTargets
    from lifelike.io.units import AXES_ONLY
    from lifelike.rig.templates import default_template
    from lifelike.types import Mesh

    try:
        anny = default_template("arkit")
    except MissingDependencyError as exc:
        missing(str(exc))
    own = {"surprise": "browInnerUp", "blink": "eyeBlinkLeft", "grin": "mouthSmileLeft", "frown": "browDownLeft",
           "pucker": "mouthPucker", "open": "jawOpen"}
    targets = {name: anny.deltas[anny.names.index(unit)] for name, unit in own.items()}
    write_glb(tmp_path / "mine.glb", CharacterExport(anny.rest, rig=MorphTargets.of(targets)))
    flip = np.array([1.0, -1.0, -1.0])  # the OBJ writer takes image space (y down, z away)
    write_obj(tmp_path / "head.obj", Mesh(anny.rest.vertices * 1.05 * flip, anny.rest.triangles), transform=AXES_ONLY)
    done = run("transfer", "--target", tmp_path / "head.obj", "--template", tmp_path / "mine.glb",
               "-o", tmp_path / "rig", "--json")
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["names"] == list(own)
    assert usd_problems(tmp_path / "rig" / "rig.usda") == []


def test_library_errors_name_parameters_and_the_cli_names_flags(tmp_path):
    """The library's message names its parameter (``workers``); the same failure through the CLI
    names the flag (``--workers``), also for a parameter whose flag is spelled otherwise."""
    from typer.testing import CliRunner

    from lifelike.batch import run_batch
    from lifelike.cli import _message, app
    from lifelike.errors import LimitExceededError, UsageError
    from lifelike.pipeline import ReconstructOptions

    (tmp_path / "photos").mkdir()
    with pytest.raises(UsageError) as refused:
        run_batch([tmp_path / "photos"], tmp_path / "out", workers=0)
    assert str(refused.value).startswith("workers must be 1 or more") and "--workers" not in str(refused.value)
    done = CliRunner().invoke(app, ["batch", str(tmp_path / "photos"), "-o", str(tmp_path / "out"), "--workers", "0"])
    assert done.exit_code == 2 and "error: --workers must be 1 or more" in done.output
    with pytest.raises(UsageError) as refused:
        ReconstructOptions(detail_method="sharpest")
    assert str(refused.value).startswith("detail_method must be") and _message(refused.value).startswith("--detail must be")
    limit = LimitExceededError("raise memory_limit_mb, or use a smaller photo (max_pixels) or preset fast",
                               parameters=("memory_limit_mb", "max_pixels", "preset"))
    assert _message(limit) == "raise --memory-limit, or use a smaller photo (--max-pixels) or --preset fast"


def test_every_flag_the_errors_are_spelled_with_is_a_flag_of_the_cli():
    """The table of spellings, and the plain ``--name`` of every parameter the library's messages
    name, are options of some command."""
    import typer.main

    from lifelike.cli import _FLAG_OF, _flag, app

    group = typer.main.get_command(app)
    flags = {opt for command in group.commands.values() for param in command.params
             for opt in (*param.opts, *param.secondary_opts)}
    assert set(_FLAG_OF.values()) <= flags
    named = ("stage_timeout", "memory_limit_mb", "max_pixels", "preset", "step", "start", "end", "face", "resume",
             "force", "workers", "address", "backend", "expressions", "detail_method", "stride", "vertex_budget", "port",
             "camera", "method")
    assert {name: _flag(name) for name in named if _flag(name) not in flags} == {}


def test_a_batch_error_keeps_its_parameters_across_a_worker():
    """Worker results are pickled: an error and a failed photo's summary keep the parameters
    their message names, and the batch display writes them as flags."""
    import pickle

    from lifelike.batch.manifest import PhotoSummary
    from lifelike.cli import _spelled
    from lifelike.errors import LimitExceededError

    error = pickle.loads(pickle.dumps(LimitExceededError("raise stage_timeout", parameters=("stage_timeout",))))
    assert type(error) is LimitExceededError and error.parameters == ("stage_timeout",)
    summary = pickle.loads(pickle.dumps(PhotoSummary(
        input="a.jpg", name="a", sha256=None, status="failed", error=str(error), error_type="LimitExceededError",
        exit_code=10, seconds=1.0, error_parameters=list(error.parameters))))
    assert summary.record()["error_parameters"] == ["stage_timeout"]
    assert _spelled(summary.error, summary.error_parameters) == "raise --stage-timeout"


def test_demo_runs_reconstruct_with_its_own_defaults(tmp_path, monkeypatch):
    """``demo`` passes no option of its own to the stages: the options it reaches the pipeline
    with are those of ``reconstruct PHOTO -o OUT`` without flags."""
    from typer.testing import CliRunner

    import lifelike.pipeline
    from lifelike.cli import app
    from lifelike.errors import NoFaceError

    seen = []

    def stop_here(photo, options, progress=None):
        seen.append(options)
        raise NoFaceError("stopped before any stage")

    monkeypatch.setattr(lifelike.pipeline, "reconstruct", stop_here)
    photo = tmp_path / "photo.jpg"
    photo.write_bytes(b"not read")
    runner = CliRunner()
    assert runner.invoke(app, ["demo", "--photo", str(photo), "-o", str(tmp_path / "a"), "-q"]).exit_code == 6
    assert runner.invoke(app, ["reconstruct", str(photo), "-o", str(tmp_path / "b"), "-q"]).exit_code == 6
    assert len(seen) == 2 and seen[0] == seen[1] and seen[0].stage_timeout == 900.0


def test_an_error_raised_outside_a_command_also_names_the_flag(monkeypatch, capsys):
    """``main`` catches what escapes the commands' own handlers and spells it as ``_fail`` does."""
    from lifelike import cli
    from lifelike.errors import UsageError

    def refuse():
        raise UsageError("stage_timeout must be positive", parameters=("stage_timeout",))

    monkeypatch.setattr(cli, "app", refuse)
    with pytest.raises(SystemExit) as stopped:
        cli.main()
    assert stopped.value.code == UsageError.exit_code
    assert capsys.readouterr().err == "error: --stage-timeout must be positive\n"
