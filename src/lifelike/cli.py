"""The ``lifelike`` command line: a thin layer over :func:`lifelike.pipeline.reconstruct`.

Every failure a user can cause is a :class:`~lifelike.errors.LifelikeError`: the CLI prints its
one-line message and exits with the class's code (README: "Exit codes"); no traceback.
"""

from __future__ import annotations

import json
import logging
import sys
from enum import Enum
from pathlib import Path
from typing import Optional

import typer

from lifelike import __version__
from lifelike.errors import LifelikeError
from lifelike.terminal import BatchView, StageProgress, Working, stop_working

app = typer.Typer(
    name="lifelike",
    help="One photo of a face -> an animation-ready 3D character (mesh with wrinkles, hair strands, blendshapes).",
    add_completion=True,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)

# The choices, spelled here so that `--help` and shell completion need no heavy import;
# tests/test_cli.py checks them against lifelike.pipeline and lifelike.batch.
Preset = Enum("Preset", {name: name for name in ("fast", "balanced", "best")}, type=str)
Detail = Enum("Detail", {name: name for name in ("residual", "thesis")}, type=str)
Expressions = Enum("Expressions", {name: name for name in ("all", "arkit", "thesis7")}, type=str)
Backend = Enum("Backend", {name: name for name in ("local", "dask", "ray")}, type=str)

EXPRESSIONS_HELP = ("Blendshapes. all (default): the template's own shapes, plus the thesis's 7 expressions "
                    "(section 4.4) mixed from ARKit units when the template has them; arkit: the template's own "
                    "shapes only (the 52 ARKit units of the default template, any names of yours); thesis7: only "
                    "the 7 mixes (needs the ARKit units).")

DENSE_MORPHS_HELP = ("Write every morph target densely (glTF, and USD without pointIndices), for importers "
                     "that do not read sparse accessors; the files get larger.")


def _value(choice):
    """An Enum choice as its plain string (None stays None)."""
    return None if choice is None else getattr(choice, "value", choice)


def _setup_logging(quiet: bool, verbose: bool) -> None:
    # The level goes on the stderr handler, not on the logger: warnings must still reach
    # result.json's "warnings" when --quiet hides them from the terminal.
    handler = logging.StreamHandler(sys.stderr)
    handler.setLevel(logging.ERROR if quiet else (logging.DEBUG if verbose else logging.WARNING))
    handler.setFormatter(logging.Formatter("%(levelname)s: %(message)s"))
    root = logging.getLogger("lifelike")
    root.handlers = [h for h in root.handlers if not isinstance(h, logging.StreamHandler)] + [handler]
    root.setLevel(logging.DEBUG if verbose else logging.INFO)


def _run_job(text: str, quiet: bool, verbose: bool, json_output: bool, job, /, *args, **kwargs) -> dict | None:
    """Run ``job(*args, **kwargs)`` (one of :mod:`lifelike.jobs`) under a spinner saying ``text``.

    Logging is errors only with -q or --json; a library error becomes the one-line message and its
    exit code; with --json the summary is printed. Returns the summary for the command's own closing
    line, or None when there is none to print (-q, --json).
    """
    _setup_logging(quiet or json_output, verbose)
    working = Working(quiet or json_output, text).start()
    try:
        summary = job(*args, **kwargs)
    except LifelikeError as error:
        _fail(error)
    working.stop()
    if json_output:
        typer.echo(json.dumps(summary, indent=2, default=str))
    return None if quiet or json_output else summary


def _executable() -> str:
    """How this command was started, as the user can type it again (the console script's real path)."""
    import shutil

    argv0 = Path(sys.argv[0])
    if argv0.name == "__main__.py" or argv0.suffix == ".py":
        return f"{sys.executable} -m lifelike"
    found = shutil.which(str(argv0))  # a bare name is looked up on PATH, as the shell did
    return str(Path(found).absolute() if found else argv0.absolute())


#: Library parameters whose flag is not ``--`` and the name with hyphens for underscores.
_FLAG_OF: dict[str, str] = {
    "detail_method": "--detail",  # ReconstructOptions.detail_method
    "method": "--detail",  # refine_job / recover_detail
    "memory_limit_mb": "--memory-limit",  # ReconstructOptions.memory_limit_mb, limits.guarded
}


def _flag(parameter: str) -> str:
    return _FLAG_OF.get(parameter, "--" + parameter.replace("_", "-"))


def _spelled(message: str, parameters) -> str:
    """``message`` with each library parameter it names (``parameters``) written as the CLI's flag."""
    return LifelikeError(message, parameters=tuple(parameters)).message_for({name: _flag(name) for name in parameters})


def _message(error: LifelikeError) -> str:
    return _spelled(str(error), error.parameters)


def _fail(error: LifelikeError) -> None:
    stop_working()
    typer.echo(f"error: {_message(error)}", err=True)
    raise typer.Exit(code=error.exit_code)


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"lifelike {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: bool = typer.Option(False, "--version", help="Print the version and exit.", is_eager=True,
                                 callback=_print_version),
) -> None:
    """One photo of a face -> an animation-ready 3D character."""


# The stage options of `reconstruct` and `batch`, and the output options of every command,
# defined once: the same flag, default and help wherever it appears.
_FACE = typer.Option(0, "--face", help="Which face when the photo has several (0 = largest).")
_STRIDE = typer.Option(None, "--stride", help="Pixels between mesh vertices (1 = every pixel). Default: 1, or what fits the vertex budget.")
_VERTEX_BUDGET = typer.Option(None, "--vertex-budget", help="Most vertices the character mesh may have (default: the preset's, 150k balanced; full-resolution detail stays in the maps).")
_MAX_PIXELS = typer.Option(40_000_000, "--max-pixels", help="Downscale photos with more pixels than this (with a warning).")
_BOMB_PIXELS = typer.Option(250_000_000, "--bomb-pixels", help="Refuse images whose header declares more pixels (decompression bombs).")
_SEED = typer.Option(0, "--seed", help="Seed for every random choice: same photo + seed = same files.")
_PRESET = typer.Option(Preset.balanced, "--preset", help="Time against detail: fast, balanced or best (also wraps the whole head).")
_WRINKLES = typer.Option(True, "--wrinkles/--no-wrinkles", help="Recover wrinkles into the geometry (chapter 2).")
_DETAIL = typer.Option(None, "--detail", help="Detail method: residual (default, measured best) or thesis (the thesis's per-wrinkle model).")
_HAIR = typer.Option(True, "--hair/--no-hair", help="Grow 3D facial-hair strands (chapter 3).")
_EXPRESSIONS = typer.Option(None, "--expressions", help=EXPRESSIONS_HELP)
_NO_EXPRESSIONS = typer.Option(False, "--no-expressions", help="Skip the rig (no blendshapes).")
_TEMPLATE = typer.Option(None, "--template", help="Your own expression template: a GLB with named morph targets.")
_HEAD = typer.Option(None, "--head/--no-head", help="The whole MakeHuman head (standard topology and UVs, eyes, teeth, tongue) as character.glb/.usdz, the pixel-aligned face as face.glb (default: on; off in --preset fast).")
_DENSE_MORPHS = typer.Option(False, "--dense-morphs", help=DENSE_MORPHS_HELP)
_FACE_ONLY = typer.Option(False, "--output-face-only", help="Only the pixel-aligned face mesh, as character.glb/.usdz/.obj/.ply (no head): what `lifelike refine` and face-sheet users need.")
_QUIET = typer.Option(False, "--quiet", "-q", help="No progress display, errors only.")
_VERBOSE = typer.Option(False, "--verbose", "-v", help="Debug logging.")


def _stage_flags(
    face: int = _FACE,
    stride: Optional[int] = _STRIDE,
    vertex_budget: Optional[int] = _VERTEX_BUDGET,
    max_pixels: int = _MAX_PIXELS,
    bomb_pixels: int = _BOMB_PIXELS,
    seed: int = _SEED,
    preset: Preset = _PRESET,
    wrinkles: bool = _WRINKLES,
    detail: Optional[Detail] = _DETAIL,
    hair: bool = _HAIR,
    expressions: Optional[Expressions] = _EXPRESSIONS,
    no_expressions: bool = _NO_EXPRESSIONS,
    template: Optional[Path] = _TEMPLATE,
    head: Optional[bool] = _HEAD,
    dense_morphs: bool = _DENSE_MORPHS,
    face_only: bool = _FACE_ONLY,
) -> None:
    """The stage flags that ``reconstruct`` and ``batch`` share: their one definition."""


def _with_stage_flags(command):
    """``command`` with the flags of :func:`_stage_flags` where its ``stage`` parameter stands.

    Typer reads a command's flags from its signature and type hints; this sets both, so each
    command lists the shared flags without repeating them, and receives their values as the one
    dict ``stage``.
    """
    import functools
    import inspect

    shared = inspect.signature(_stage_flags).parameters
    own = list(inspect.signature(command).parameters.values())
    at = [p.name for p in own].index("stage")

    @functools.wraps(command)
    def with_flags(**values):
        return command(stage={name: values.pop(name) for name in shared}, **values)

    with_flags.__signature__ = inspect.Signature([*own[:at], *shared.values(), *own[at + 1:]])
    hints = {name: hint for name, hint in command.__annotations__.items() if name != "stage"}
    with_flags.__annotations__ = {**hints, **_stage_flags.__annotations__}
    return with_flags


def _options(stage: dict, stage_timeout: float, memory_limit: float):
    """The CLI's stage flags (shared by reconstruct and batch) as ReconstructOptions."""
    from dataclasses import replace

    from lifelike.pipeline import preset_options

    s = stage
    options = preset_options(
        _value(s["preset"]), face=s["face"], stride=s["stride"], vertex_budget=s["vertex_budget"],
        max_pixels=s["max_pixels"], bomb_pixels=s["bomb_pixels"], seed=s["seed"], wrinkles=s["wrinkles"],
        detail_method=_value(s["detail"]), hair=s["hair"], template=None if s["template"] is None else str(s["template"]),
        head=False if s["face_only"] else s["head"],
    )
    options = replace(options, stage_timeout=stage_timeout or None, memory_limit_mb=memory_limit or None,
                      dense_morphs=s["dense_morphs"])
    if s["no_expressions"] or s["expressions"] is not None:
        options = replace(options, expressions=None if s["no_expressions"] else _value(s["expressions"]))
    return options


@app.command()
@_with_stage_flags
def reconstruct(
    photo: Path = typer.Argument(..., help="The photo (JPEG, PNG, TIFF, WebP) with one face, or a video (rest shape by structure from motion, section 4.4)."),
    output: Path = typer.Option(..., "-o", "--output", help="Folder for the results (created; must be empty unless --force)."),
    force: bool = typer.Option(False, "--force", help="Replace the contents of a non-empty output folder."),
    stage: dict = None,  # the flags of _stage_flags (see _with_stage_flags)
    stage_timeout: float = typer.Option(900.0, "--stage-timeout", help="Seconds any one stage may run (0 = no limit); past it the run stops with exit 10."),
    memory_limit: float = typer.Option(0.0, "--memory-limit", help="MB of memory the process may use during a stage (0 = no limit); past it the run stops with exit 10."),
    quiet: bool = _QUIET,
    json_output: bool = typer.Option(False, "--json", help="Print a JSON summary (result.json's content) on stdout."),
    verbose: bool = _VERBOSE,
) -> None:
    """Reconstruct a 3D character from one photo into OUTPUT.

    Writes character.glb and character.usdz (the whole head on a standard topology: baked colour,
    normal and displacement maps, eyes, teeth, tongue, blendshapes on all of them and on the
    hair), face.glb/.obj/.ply (the pixel-aligned face), maps/, pictures of every stage,
    report.html and result.json.

    Example: lifelike reconstruct photo.jpg -o out

    Example (fast, no hair, only the thesis's 7 expressions): lifelike reconstruct photo.jpg -o out --preset fast --no-hair --expressions thesis7

    Example (the rest shape from a video): lifelike reconstruct talk.mp4 -o out --json
    """
    from lifelike.outputs import prepare_output, write_outputs
    from lifelike.pipeline import STAGES, reconstruct as run

    _setup_logging(quiet or json_output, verbose)
    try:
        options = _options(stage, stage_timeout, memory_limit)
        prepare_output(output, force=force)
        with StageProgress(quiet or json_output, len(STAGES) + 1) as progress:
            character = run(photo, options, progress=progress)
            progress("export")
            result = write_outputs(character, output, force=force)
    except LifelikeError as error:
        _fail(error)
    if json_output:
        typer.echo(json.dumps(result, indent=2))
    elif not quiet:
        typer.echo(f"wrote {output}/ (character.glb, character.usdz, report.html, ...) in "
                   f"{sum(result['seconds'].values()):.1f} s; look at it with: {_executable()} view {output}")


def _with_defaults(command, **given):
    """Call the typer ``command`` from Python: each parameter not ``given`` takes its option's
    default, so a command that runs another (``demo`` runs ``reconstruct``) never repeats them."""
    import inspect

    values = {}
    for name, parameter in inspect.signature(command).parameters.items():
        default = parameter.default
        values[name] = given[name] if name in given else getattr(default, "default", default)
    return command(**values)


@app.command()
def demo(
    photo: Optional[Path] = typer.Option(None, "--photo", help="A photo of your own (default: matplotlib's bundled Grace Hopper portrait)."),
    output: Path = typer.Option(Path("demo-out"), "-o", "--output", help="Folder for the results."),
    force: bool = typer.Option(False, "--force", help="Replace the contents of the output folder."),
    quiet: bool = _QUIET,
    json_output: bool = typer.Option(False, "--json", help="Print a JSON summary on stdout."),
    verbose: bool = _VERBOSE,
) -> None:
    """Run the main job on a bundled photo and say where the results are.

    Example: lifelike demo -o demo-out --force
    """
    if photo is None:
        import matplotlib.cbook

        photo = Path(matplotlib.cbook.get_sample_data("grace_hopper.jpg", asfileobj=False))
    _with_defaults(reconstruct, photo=photo, output=output, force=force, quiet=quiet, json_output=json_output,
                   verbose=verbose)
    if json_output or quiet:
        return
    typer.echo(f"results: {output.resolve()}")
    typer.echo(f"  report:  {(output / 'report.html').resolve()}")
    typer.echo(f"  viewer:  {_executable()} view {output}")
    typer.echo(f"  files:   {output / 'character.glb'} (Blender, Unreal, Unity, three.js), {output / 'character.usdz'} (USD)")


@app.command()
def refine(
    photo: Path = typer.Argument(..., help="The photo the mesh is aligned with."),
    mesh: Path = typer.Option(..., "--mesh", help="Your mesh (OBJ, PLY, GLB), e.g. from DECA, 3DDFA or a scanner, aligned with the photo."),
    output: Path = typer.Option(..., "-o", "--output", help="Folder for the refined mesh, maps and result.json."),
    camera: Optional[Path] = typer.Option(None, "--camera", help="Camera sidecar JSON: {'matrix': 4x4 mesh->image pixels} or lifelike's export scale/origin. Default: MESH.camera.json if present, else the mesh is in image pixels."),
    detail: Detail = typer.Option(Detail.residual, "--detail", help="Detail method: residual (default) or thesis."),
    force: bool = typer.Option(False, "--force", help="Replace a non-empty output folder."),
    quiet: bool = _QUIET,
    json_output: bool = typer.Option(False, "--json", help="Print a JSON summary on stdout."),
    verbose: bool = _VERBOSE,
) -> None:
    """Add the photo's wrinkles to anyone's mesh, on its own vertices and topology (thesis 1.2.4, 2.3).

    Example: lifelike refine photo.jpg --mesh deca.obj --camera deca.camera.json -o refined
    """
    from lifelike.jobs import refine_job

    summary = _run_job("recovering the photo's detail", quiet, verbose, json_output, refine_job, photo, mesh, output,
                       camera=camera, method=_value(detail), force=force)
    if summary:
        typer.echo(f"wrote {output / summary['output']}: {summary['vertices_moved']} of {summary['vertices']} vertices moved")


@app.command()
def transfer(
    target: Path = typer.Option(..., "--target", help="The mesh to rig (OBJ, PLY, GLB, USD), Y up, facing +Z."),
    output: Path = typer.Option(..., "-o", "--output", help="Folder for rig.glb, rig.usda, expressions/*.obj, expressions.png."),
    template: Optional[Path] = typer.Option(None, "--template", help="A template with morph targets (GLB/USD); default: the MakeHuman head with 52 ARKit units."),
    expressions: Expressions = typer.Option(Expressions.all, "--expressions", help=EXPRESSIONS_HELP),
    dense_morphs: bool = _DENSE_MORPHS,
    force: bool = typer.Option(False, "--force", help="Replace a non-empty output folder."),
    quiet: bool = _QUIET,
    json_output: bool = typer.Option(False, "--json", help="Print a JSON summary on stdout."),
    verbose: bool = _VERBOSE,
) -> None:
    """Transfer a template's blendshapes onto any face mesh (chapter 4).

    Example: lifelike transfer --target scan.obj -o rig

    Example (your own template and its shape names): lifelike transfer --target scan.obj --template mine.glb -o rig
    """
    from lifelike.jobs import transfer_job

    summary = _run_job("transferring the expressions", quiet, verbose, json_output, transfer_job, target, output,
                       template=template, expressions=_value(expressions), force=force, dense_morphs=dense_morphs)
    if summary:
        typer.echo(f"wrote {output}/rig.glb with {summary['blendshapes']} blendshapes")


@app.command()
def animate(
    video: Path = typer.Argument(..., help="The performer's video (MP4, MOV, AVI...)."),
    rig: Path = typer.Option(..., "--rig", help="The rig to drive: a GLB/USD with named morph targets, e.g. OUT/character.glb."),
    output: Path = typer.Option(..., "-o", "--output", help="Folder for animation.glb, animation.usda, animation.csv (Live Link Face layout), preview.png."),
    step: int = typer.Option(1, "--step", help="Use every STEP-th frame."),
    start: Optional[float] = typer.Option(None, "--start", help="Start time, seconds."),
    end: Optional[float] = typer.Option(None, "--end", help="End time, seconds."),
    credit: Optional[str] = typer.Option(None, "--credit", help="A credit line for the preview (the bundled test clip's author is credited automatically)."),
    face: int = typer.Option(0, "--face", help="Which face to follow, chosen where faces first appear, by decreasing size (0 = the largest)."),
    no_smooth: bool = typer.Option(False, "--no-smooth", help="Raw per-frame weights and head pose (no one-euro filter)."),
    pose_step: float = typer.Option(5.0, "--pose-step", help="Degrees between the head poses the rig is calibrated at; 15 needs a third to a quarter of the renderings, less exact for large head turns."),
    force: bool = typer.Option(False, "--force", help="Replace a non-empty output folder."),
    quiet: bool = _QUIET,
    json_output: bool = typer.Option(False, "--json", help="Print a JSON summary on stdout."),
    verbose: bool = _VERBOSE,
) -> None:
    """Capture a performer's expressions from a video and put them on a rig (thesis 4.7).

    Example: lifelike animate talk.mp4 --rig out/character.glb -o anim --step 2
    """
    from lifelike.jobs import animate_job

    summary = _run_job("capturing the performance", quiet, verbose, json_output, animate_job, video, rig, output,
                       step=step, start=start, end=end, credit=credit, face=face, smooth=not no_smooth,
                       pose_step=pose_step, force=force)
    if summary:
        typer.echo(f"wrote {output}/animation.glb: {summary['frames']} frames, {len(summary['lost_frames'])} skipped")


@app.command()
def view(
    outdir: Path = typer.Argument(..., help="An output folder of `lifelike reconstruct` (holding character.glb)."),
    port: int = typer.Option(8765, "--port", help="Port on 127.0.0.1 (0 = any free port)."),
    no_browser: bool = typer.Option(False, "--no-browser", help="Only print the address; do not open a browser."),
    check: bool = typer.Option(False, "--check", help="Serve on a free port, load everything the page loads, stop: exit 0 if the viewer works."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Errors only."),
    json_output: bool = typer.Option(False, "--json", help="With --check: print what was loaded as JSON."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Debug logging (every request)."),
) -> None:
    """Show the character in a browser: blendshape sliders, expression presets, hair, a movable light.

    Serves OUTDIR on 127.0.0.1 only, with the three.js the package carries; Ctrl-C stops it.

    Example: lifelike view out

    Example (is everything there? exit 0 if so): lifelike view out --check
    """
    from lifelike.viewer import check as check_viewer, view as serve

    _setup_logging(quiet or json_output, verbose)
    try:
        if check:
            summary = check_viewer(outdir)
        else:
            serve(outdir, port, open_browser=not no_browser,
                  on_ready=lambda url: typer.echo(f"viewer of {outdir} at {url} (Ctrl-C to stop)"))
            return
    except LifelikeError as error:
        _fail(error)
    if json_output:
        typer.echo(json.dumps(summary, indent=2))
    elif not quiet:
        typer.echo(f"viewer of {outdir} works: {len(summary['fetched'])} files loaded, "
                   f"three.js {summary['three_version']} from {summary['three_dir']}")


@app.command()
@_with_stage_flags
def batch(
    inputs: list[Path] = typer.Argument(..., help="Photos, folders (searched recursively for images) and .txt lists of paths."),
    output: Path = typer.Option(..., "-o", "--output", help="Folder for the results: one sub-folder per photo and manifest.jsonl."),
    workers: Optional[int] = typer.Option(None, "--workers", "-j", help="Parallel photos. Default: every core (local) or every worker of the cluster."),
    backend: Backend = typer.Option(Backend.local, "--backend", help="local (process pool), dask or ray (pip install 'lifelike\\[dask]' / 'lifelike\\[ray]')."),
    address: Optional[str] = typer.Option(None, "--address", help="Cluster to connect to: tcp://HOST:8786 (dask) or HOST:6379 (ray). Default: start a local one."),
    resume: bool = typer.Option(False, "--resume", help="Continue an earlier batch: skip photos done with unchanged input, redo the rest."),
    force: bool = typer.Option(False, "--force", help="Redo every photo even if done (and write into a non-empty folder)."),
    stage: dict = None,  # the flags of _stage_flags (see _with_stage_flags)
    stage_timeout: float = typer.Option(900.0, "--stage-timeout", help="Seconds any one stage may run per photo (0 = no limit)."),
    memory_limit: float = typer.Option(0.0, "--memory-limit", help="MB a photo's process may use during a stage (0 = no limit)."),
    quiet: bool = _QUIET,
    json_output: bool = typer.Option(False, "--json", help="JSON lines on stdout: one per finished photo, then a summary."),
    verbose: bool = _VERBOSE,
) -> None:
    """Reconstruct every photo of INPUTS into OUTPUT/<name>/, on all cores or a Dask/Ray cluster.

    Each photo's folder holds what `reconstruct` writes; OUTPUT/manifest.jsonl gets a line per photo.

    A photo that fails is recorded and the batch goes on. Exit codes: 0 every photo done;
    13 some photos failed (see the manifest); 130 interrupted (rerun with --resume);
    otherwise the error's code (README) when the batch could not start.

    Example: lifelike batch photos/ -o out --workers 2

    Example (a Dask cluster): lifelike batch photos/ list.txt -o out --backend dask --address tcp://HOST:8786 --resume
    """
    from lifelike.batch import run_batch

    _setup_logging(quiet or json_output, verbose)
    view = BatchView(json_output, quiet, spell=_spelled)
    try:
        options = _options(stage, stage_timeout, memory_limit)
        report = run_batch(inputs, output, options, workers=workers, backend=_value(backend), address=address,
                           resume=resume, force=force, progress=view)
    except LifelikeError as error:
        view.close()
        _fail(error)
    except KeyboardInterrupt:
        view.close()
        typer.echo(f"interrupted: finished photos are recorded in {output / 'manifest.jsonl'}; "
                   "rerun with --resume to do the rest", err=True)
        raise typer.Exit(code=130)
    view.close()
    summary = {"event": "summary", "total": report.total, "ok": report.ok, "failed": report.failed,
               "skipped": report.skipped, "workers": report.workers, "backend": report.backend,
               "wall_s": report.wall_seconds, "manifest": str(output / "manifest.jsonl"), "exit_code": report.exit_code}
    if json_output:
        typer.echo(json.dumps(summary))
    elif not quiet:
        typer.echo(f"{report.ok} done, {report.failed} failed, {report.skipped} already done, in {report.wall_seconds:.1f} s "
                   f"on {report.workers} {report.backend} worker(s); manifest: {output / 'manifest.jsonl'}", err=True)
    raise typer.Exit(code=report.exit_code)


def main() -> None:
    """Console-script entry point."""
    try:
        app()
    except LifelikeError as error:  # raised outside a command's own handler
        typer.echo(f"error: {_message(error)}", err=True)
        sys.exit(error.exit_code)


if __name__ == "__main__":
    main()
