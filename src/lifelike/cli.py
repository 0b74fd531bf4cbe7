"""The ``lifelike`` command line: a thin layer over :func:`lifelike.pipeline.reconstruct`.

Every failure a user can cause is a :class:`~lifelike.errors.LifelikeError`: the CLI prints its
one-line message and exits with the class's code (README: "Exit codes"); no traceback.
"""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path
from typing import Optional

import typer

from lifelike import __version__
from lifelike.errors import LifelikeError

app = typer.Typer(
    name="lifelike",
    help="One photo of a face -> an animation-ready 3D character (mesh with wrinkles, hair strands, blendshapes).",
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)

_state = {"quiet": False}


def _setup_logging(quiet: bool, verbose: bool) -> None:
    # The level goes on the stderr handler, not on the logger: warnings must still reach
    # result.json's "warnings" when --quiet hides them from the terminal.
    handler = logging.StreamHandler(sys.stderr)
    handler.setLevel(logging.ERROR if quiet else (logging.DEBUG if verbose else logging.WARNING))
    handler.setFormatter(logging.Formatter("%(levelname)s: %(message)s"))
    root = logging.getLogger("lifelike")
    root.handlers = [h for h in root.handlers if not isinstance(h, logging.StreamHandler)] + [handler]
    root.setLevel(logging.DEBUG if verbose else logging.INFO)


class _StageProgress:
    """A rich status line on stderr naming the running stage (nothing when quiet or not a TTY)."""

    def __init__(self, quiet: bool, total: int):
        self.enabled = not quiet and sys.stderr.isatty()  # no bar, and no stray newline, in logs
        self._progress = None
        self._task = None
        self._total = total

    def __enter__(self):
        if self.enabled:
            from rich.console import Console
            from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

            self._progress = Progress(SpinnerColumn(), TextColumn("{task.description:<14}"), BarColumn(),
                                      TextColumn("{task.completed}/{task.total}"), TimeElapsedColumn(),
                                      console=Console(stderr=True), transient=True)
            self._progress.__enter__()
            self._task = self._progress.add_task("starting", total=self._total)
        return self

    def __call__(self, stage: str) -> None:
        if self._progress is not None:
            done = self._progress.tasks[0].completed
            self._progress.update(self._task, description=stage, completed=min(done + (1 if done or stage != "load" else 0), self._total))

    def __exit__(self, *exc):
        if self._progress is not None:
            self._progress.__exit__(*exc)
        return False


def _fail(error: LifelikeError) -> None:
    typer.echo(f"error: {error}", err=True)
    raise typer.Exit(code=error.exit_code)


@app.callback()
def _main(
    version: bool = typer.Option(False, "--version", help="Print the version and exit."),
) -> None:
    if version:
        typer.echo(f"lifelike {__version__}")
        raise typer.Exit()


def _options(preset, face, stride, vertex_budget, max_pixels, bomb_pixels, seed, wrinkles, detail, hair,
             expressions, no_expressions, template, head, stage_timeout, memory_limit):
    """The CLI's stage options (shared by reconstruct and batch) as ReconstructOptions."""
    from dataclasses import replace

    from lifelike.pipeline import preset_options

    options = preset_options(
        preset, face=face, stride=stride, vertex_budget=vertex_budget,
        max_pixels=max_pixels, bomb_pixels=bomb_pixels, seed=seed, wrinkles=wrinkles, detail_method=detail,
        hair=hair, template=None if template is None else str(template), head=head,
    )
    options = replace(options, stage_timeout=stage_timeout or None, memory_limit_mb=memory_limit or None)
    if no_expressions or expressions is not None:
        options = replace(options, expressions=None if no_expressions else expressions)
    return options


@app.command()
def reconstruct(
    photo: Path = typer.Argument(..., help="The photo (JPEG, PNG, TIFF, WebP) with one face, or a video (rest shape by structure from motion, section 4.4)."),
    output: Path = typer.Option(..., "-o", "--output", help="Folder for the results (created; must be empty unless --force)."),
    force: bool = typer.Option(False, "--force", help="Replace the contents of a non-empty output folder."),
    face: int = typer.Option(0, "--face", help="Which face when the photo has several (0 = largest)."),
    stride: Optional[int] = typer.Option(None, "--stride", help="Pixels between mesh vertices (1 = every pixel). Default: 1, or what fits the vertex budget."),
    vertex_budget: Optional[int] = typer.Option(None, "--vertex-budget", help="Most vertices the character mesh may have (default: the preset's, 150k balanced; full-resolution detail stays in the maps)."),
    max_pixels: int = typer.Option(40_000_000, "--max-pixels", help="Downscale photos with more pixels than this (with a warning)."),
    bomb_pixels: int = typer.Option(250_000_000, "--bomb-pixels", help="Refuse images whose header declares more pixels (decompression bombs)."),
    seed: int = typer.Option(0, "--seed", help="Seed for every random choice: same photo + seed = same files."),
    preset: str = typer.Option("balanced", "--preset", help="fast | balanced | best: time against detail."),
    wrinkles: bool = typer.Option(True, "--wrinkles/--no-wrinkles", help="Recover wrinkles into the geometry (chapter 2)."),
    detail: Optional[str] = typer.Option(None, "--detail", help="Detail method: residual (default, measured best) or thesis (the thesis's per-wrinkle model)."),
    hair: bool = typer.Option(True, "--hair/--no-hair", help="Grow 3D facial-hair strands (chapter 3)."),
    expressions: Optional[str] = typer.Option(None, "--expressions", help="Blendshapes: all (52 ARKit + the thesis's 7, default), arkit or thesis7."),
    no_expressions: bool = typer.Option(False, "--no-expressions", help="Skip the rig (no blendshapes)."),
    template: Optional[Path] = typer.Option(None, "--template", help="Your own expression template: a GLB with named morph targets."),
    stage_timeout: float = typer.Option(900.0, "--stage-timeout", help="Seconds any one stage may run (0 = no limit); past it the run stops with exit 10."),
    memory_limit: float = typer.Option(0.0, "--memory-limit", help="MB of memory the process may use during a stage (0 = no limit); past it the run stops with exit 10."),
    head: Optional[bool] = typer.Option(None, "--head/--no-head", help="The whole MakeHuman head (standard topology and UVs, eyes, teeth, tongue) as character.glb/.usdz, the pixel-aligned face as face.glb (default: on; off in --preset fast)."),
    face_only: bool = typer.Option(False, "--output-face-only", help="Only the pixel-aligned face mesh, as character.glb/.usdz/.obj/.ply (no head): what `lifelike refine` and face-sheet users need."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress display, errors only."),
    json_output: bool = typer.Option(False, "--json", help="Print a JSON summary (result.json's content) on stdout."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Debug logging."),
) -> None:
    """Reconstruct a 3D character from one photo into OUTPUT.

    Writes character.glb and character.usdz (the whole head on a standard topology: baked colour,
    normal and displacement maps, eyes, teeth, tongue, blendshapes on all of them and on the
    hair), face.glb/.obj/.ply (the pixel-aligned face), maps/, pictures of every stage,
    report.html and result.json.
    """
    from lifelike.outputs import prepare_output, write_outputs
    from lifelike.pipeline import STAGES, reconstruct as run

    _setup_logging(quiet or json_output, verbose)
    try:
        options = _options(preset, face, stride, vertex_budget, max_pixels, bomb_pixels, seed, wrinkles, detail, hair,
                           expressions, no_expressions, template, False if face_only else head, stage_timeout,
                           memory_limit)
        prepare_output(output, force=force)
        with _StageProgress(quiet or json_output, len(STAGES) + 1) as progress:
            character = run(photo, options, progress=progress)
            progress("export")
            result = write_outputs(character, output, force=force)
    except LifelikeError as error:
        _fail(error)
    if json_output:
        typer.echo(json.dumps(result, indent=2))
    elif not quiet:
        typer.echo(f"wrote {output}/ (character.glb, character.usdz, report.html, ...) in "
                   f"{sum(result['seconds'].values()):.1f} s; look at it with: lifelike view {output}")


@app.command()
def demo(
    photo: Optional[Path] = typer.Option(None, "--photo", help="A photo of your own (default: matplotlib's bundled Grace Hopper portrait)."),
    output: Path = typer.Option(Path("demo-out"), "-o", "--output", help="Folder for the results."),
    force: bool = typer.Option(False, "--force", help="Replace the contents of the output folder."),
    quiet: bool = typer.Option(False, "--quiet", "-q"),
) -> None:
    """Run the main job on a bundled photo and say where the results are."""
    if photo is None:
        import matplotlib.cbook

        photo = Path(matplotlib.cbook.get_sample_data("grace_hopper.jpg", asfileobj=False))
    reconstruct(photo=photo, output=output, force=force, face=0, stride=None, vertex_budget=None,
                max_pixels=40_000_000, bomb_pixels=250_000_000, seed=0, preset="balanced", wrinkles=True, detail=None,
                hair=True, expressions=None, no_expressions=False, template=None, head=None, face_only=False,
                stage_timeout=900.0, memory_limit=0.0, quiet=quiet, json_output=False,
                verbose=False)
    typer.echo(f"results: {output.resolve()}")
    typer.echo(f"  report:  {(output / 'report.html').resolve()}")
    typer.echo(f"  viewer:  .venv/bin/lifelike view {output}")
    typer.echo(f"  files:   {output / 'character.glb'} (Blender, Unreal, Unity, three.js), {output / 'character.usdz'} (USD)")


@app.command()
def refine(
    photo: Path = typer.Argument(..., help="The photo the mesh is aligned with."),
    mesh: Path = typer.Option(..., "--mesh", help="Your mesh (OBJ, PLY, GLB), e.g. from DECA, 3DDFA or a scanner, aligned with the photo."),
    output: Path = typer.Option(..., "-o", "--output", help="Folder for the refined mesh, maps and result.json."),
    camera: Optional[Path] = typer.Option(None, "--camera", help="Camera sidecar JSON: {'matrix': 4x4 mesh->image pixels} or lifelike's export scale/origin. Default: MESH.camera.json if present, else the mesh is in image pixels."),
    detail: str = typer.Option("residual", "--detail", help="residual (default) or thesis."),
    force: bool = typer.Option(False, "--force", help="Replace a non-empty output folder."),
    quiet: bool = typer.Option(False, "--quiet", "-q"),
) -> None:
    """Add the photo's wrinkles to anyone's mesh, on its own vertices and topology (thesis 1.2.4, 2.3)."""
    from lifelike.jobs import refine_job

    _setup_logging(quiet, False)
    try:
        summary = refine_job(photo, mesh, output, camera=camera, method=detail, force=force)
    except LifelikeError as error:
        _fail(error)
    if not quiet:
        typer.echo(f"wrote {output / summary['output']}: {summary['vertices_moved']} of {summary['vertices']} vertices moved")


@app.command()
def transfer(
    target: Path = typer.Option(..., "--target", help="The mesh to rig (OBJ, PLY, GLB, USD), Y up, facing +Z."),
    output: Path = typer.Option(..., "-o", "--output", help="Folder for rig.glb, rig.usda, expressions/*.obj, expressions.png."),
    template: Optional[Path] = typer.Option(None, "--template", help="A template with morph targets (GLB/USD); default: the MakeHuman head with 52 ARKit units."),
    expressions: str = typer.Option("all", "--expressions", help="all, arkit or thesis7."),
    force: bool = typer.Option(False, "--force", help="Replace a non-empty output folder."),
    quiet: bool = typer.Option(False, "--quiet", "-q"),
) -> None:
    """Transfer a template's blendshapes onto any face mesh (chapter 4)."""
    from lifelike.jobs import transfer_job

    _setup_logging(quiet, False)
    try:
        summary = transfer_job(target, output, template=template, expressions=expressions, force=force)
    except LifelikeError as error:
        _fail(error)
    if not quiet:
        typer.echo(f"wrote {output}/rig.glb with {summary['blendshapes']} blendshapes")


@app.command()
def animate(
    video: Path = typer.Argument(..., help="The performer's video (MP4, MOV, AVI...)."),
    rig: Path = typer.Option(..., "--rig", help="The rig to drive: a GLB/USD with named morph targets, e.g. OUT/character.glb."),
    output: Path = typer.Option(..., "-o", "--output", help="Folder for animation.glb, animation.csv (Live Link Face layout), preview.png."),
    step: int = typer.Option(1, "--step", help="Use every STEP-th frame."),
    start: Optional[float] = typer.Option(None, "--start", help="Start time, seconds."),
    end: Optional[float] = typer.Option(None, "--end", help="End time, seconds."),
    credit: Optional[str] = typer.Option(None, "--credit", help="A credit line for the preview (the bundled test clip's author is credited automatically)."),
    force: bool = typer.Option(False, "--force", help="Replace a non-empty output folder."),
    quiet: bool = typer.Option(False, "--quiet", "-q"),
) -> None:
    """Capture a performer's expressions from a video and put them on a rig (thesis 4.7)."""
    from lifelike.jobs import animate_job

    _setup_logging(quiet, False)
    try:
        summary = animate_job(video, rig, output, step=step, start=start, end=end, credit=credit, force=force)
    except LifelikeError as error:
        _fail(error)
    if not quiet:
        typer.echo(f"wrote {output}/animation.glb: {summary['frames']} frames, {len(summary['lost_frames'])} skipped")


# ---- more commands: each engineer adds one function below this line (lazy imports inside) ----


@app.command()
def view(
    outdir: Path = typer.Argument(..., help="An output folder of `lifelike reconstruct` (holding character.glb)."),
    port: int = typer.Option(8765, "--port", help="Port on 127.0.0.1 (0 = any free port)."),
    no_browser: bool = typer.Option(False, "--no-browser", help="Only print the address; do not open a browser."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Debug logging (every request)."),
) -> None:
    """Show the character in a browser: blendshape sliders, expression presets, hair, a movable light.

    Serves OUTDIR on 127.0.0.1 only, with three.js from node_modules (`make js`); Ctrl-C stops it.
    """
    from lifelike.viewer import view as serve

    _setup_logging(False, verbose)
    try:
        serve(outdir, port, open_browser=not no_browser,
              on_ready=lambda url: typer.echo(f"viewer of {outdir} at {url} (Ctrl-C to stop)"))
    except LifelikeError as error:
        _fail(error)


class _BatchView:
    """Batch progress: a rich bar on a terminal (stderr), JSON lines on stdout with --json."""

    def __init__(self, json_lines: bool, quiet: bool):
        from rich.console import Console

        self.json_lines = json_lines
        self.console = Console(stderr=True)
        self.bar = None if (json_lines or quiet or not self.console.is_terminal) else self._make_bar()
        self.task = None

    def _make_bar(self):
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

        return Progress(TextColumn("batch"), BarColumn(), MofNCompleteColumn(),
                        TextColumn("[red]{task.fields[failed]} failed[/red]"), TextColumn("{task.fields[rate]:.1f}/min"),
                        TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(), console=self.console)

    def __call__(self, state) -> None:
        if self.json_lines:
            line = {"event": "photo" if state.last else "start", "total": state.total, "done": state.done + state.skipped,
                    "failed": state.failed, "skipped": state.skipped, "rate_per_min": round(state.rate, 3),
                    "eta_s": None if state.eta is None else round(state.eta, 1),
                    "photo": state.last.record() if state.last else None}
            typer.echo(json.dumps(line, ensure_ascii=False))
            return
        if state.last is not None and state.last.status != "ok":
            error = state.last.error if state.last.input in state.last.error else f"{state.last.input}: {state.last.error}"
            self.console.print(f"failed: {error}", markup=False, highlight=False, soft_wrap=True)
        if self.bar is not None:
            if self.task is None:
                self.bar.start()
                self.task = self.bar.add_task("batch", total=state.total, completed=state.skipped, failed=0, rate=0.0)
            self.bar.update(self.task, completed=state.skipped + state.done, failed=state.failed, rate=state.rate)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()


@app.command()
def batch(
    inputs: list[Path] = typer.Argument(..., help="Photos, folders (searched recursively for images) and .txt lists of paths."),
    output: Path = typer.Option(..., "-o", "--output", help="Folder for the results: one sub-folder per photo and manifest.jsonl."),
    workers: Optional[int] = typer.Option(None, "--workers", "-j", help="Parallel photos. Default: every core (local) or every worker of the cluster."),
    backend: str = typer.Option("local", "--backend", help="local (process pool), dask or ray (pip install 'lifelike\\[dask]' / 'lifelike\\[ray]')."),
    address: Optional[str] = typer.Option(None, "--address", help="Cluster to connect to: tcp://HOST:8786 (dask) or HOST:6379 (ray). Default: start a local one."),
    resume: bool = typer.Option(False, "--resume", help="Continue an earlier batch: skip photos done with unchanged input, redo the rest."),
    force: bool = typer.Option(False, "--force", help="Redo every photo even if done (and write into a non-empty folder)."),
    face: int = typer.Option(0, "--face", help="Which face when a photo has several (0 = largest)."),
    stride: Optional[int] = typer.Option(None, "--stride", help="Pixels between mesh vertices. Default: 1, or what fits the vertex budget."),
    vertex_budget: Optional[int] = typer.Option(None, "--vertex-budget", help="Most vertices a character mesh may have (default: the preset's)."),
    max_pixels: int = typer.Option(40_000_000, "--max-pixels", help="Downscale photos with more pixels than this (with a warning)."),
    bomb_pixels: int = typer.Option(250_000_000, "--bomb-pixels", help="Refuse images whose header declares more pixels (decompression bombs)."),
    seed: int = typer.Option(0, "--seed", help="Seed for every random choice: same photo + seed = same files."),
    preset: str = typer.Option("balanced", "--preset", help="fast | balanced | best: time against detail."),
    wrinkles: bool = typer.Option(True, "--wrinkles/--no-wrinkles", help="Recover wrinkles into the geometry (chapter 2)."),
    detail: Optional[str] = typer.Option(None, "--detail", help="Detail method: residual (default) or thesis."),
    hair: bool = typer.Option(True, "--hair/--no-hair", help="Grow 3D facial-hair strands (chapter 3)."),
    expressions: Optional[str] = typer.Option(None, "--expressions", help="Blendshapes: all (default), arkit or thesis7."),
    no_expressions: bool = typer.Option(False, "--no-expressions", help="Skip the rig."),
    template: Optional[Path] = typer.Option(None, "--template", help="Your own expression template (GLB/USD with morph targets)."),
    head: Optional[bool] = typer.Option(None, "--head/--no-head", help="The whole MakeHuman head as character.glb, the face as face.glb (default: on; off in --preset fast)."),
    face_only: bool = typer.Option(False, "--output-face-only", help="Only the pixel-aligned face mesh (no head)."),
    stage_timeout: float = typer.Option(900.0, "--stage-timeout", help="Seconds any one stage may run per photo (0 = no limit)."),
    memory_limit: float = typer.Option(0.0, "--memory-limit", help="MB a photo's process may use during a stage (0 = no limit)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress display, errors only."),
    json_output: bool = typer.Option(False, "--json", help="JSON lines on stdout: one per finished photo, then a summary."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Debug logging."),
) -> None:
    """Reconstruct every photo of INPUTS into OUTPUT/<name>/, on all cores or a Dask/Ray cluster.

    Each photo's folder holds what `reconstruct` writes; OUTPUT/manifest.jsonl gets a line per photo.

    A photo that fails is recorded and the batch goes on. Exit codes: 0 every photo done;
    13 some photos failed (see the manifest); 130 interrupted (rerun with --resume);
    otherwise the error's code (README) when the batch could not start.
    """
    from lifelike.batch import run_batch

    _setup_logging(quiet or json_output, verbose)
    view = _BatchView(json_output, quiet)
    try:
        options = _options(preset, face, stride, vertex_budget, max_pixels, bomb_pixels, seed, wrinkles, detail, hair,
                           expressions, no_expressions, template, False if face_only else head, stage_timeout,
                           memory_limit)
        report = run_batch(inputs, output, options, workers=workers, backend=backend, address=address,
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
        typer.echo(f"error: {error}", err=True)
        sys.exit(error.exit_code)


if __name__ == "__main__":
    main()
