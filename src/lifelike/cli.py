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
    level = logging.ERROR if quiet else (logging.DEBUG if verbose else logging.WARNING)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(levelname)s: %(message)s"))
    root = logging.getLogger("lifelike")
    root.handlers = [h for h in root.handlers if not isinstance(h, logging.StreamHandler)] + [handler]
    root.setLevel(level)


class _StageProgress:
    """A rich status line on stderr naming the running stage (nothing when quiet or not a TTY)."""

    def __init__(self, quiet: bool, total: int):
        self.enabled = not quiet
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


@app.command()
def reconstruct(
    photo: Path = typer.Argument(..., help="The photo (JPEG, PNG, TIFF, WebP) with one face."),
    output: Path = typer.Option(..., "-o", "--output", help="Folder for the results (created; must be empty unless --force)."),
    force: bool = typer.Option(False, "--force", help="Replace the contents of a non-empty output folder."),
    face: int = typer.Option(0, "--face", help="Which face when the photo has several (0 = largest)."),
    stride: Optional[int] = typer.Option(None, "--stride", help="Pixels between mesh vertices (1 = every pixel). Default: 1, or what fits the vertex budget."),
    vertex_budget: int = typer.Option(300_000, "--vertex-budget", help="Most vertices the character mesh may have."),
    max_pixels: int = typer.Option(40_000_000, "--max-pixels", help="Downscale photos with more pixels than this (with a warning)."),
    bomb_pixels: int = typer.Option(250_000_000, "--bomb-pixels", help="Refuse images whose header declares more pixels (decompression bombs)."),
    seed: int = typer.Option(0, "--seed", help="Seed for every random choice: same photo + seed = same files."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress display, errors only."),
    json_output: bool = typer.Option(False, "--json", help="Print a JSON summary (result.json's content) on stdout."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Debug logging."),
) -> None:
    """Reconstruct a 3D character from one photo into OUTPUT.

    Writes character.glb, character.obj (+ .mtl, texture), landmarks.png, lighting.png, maps/ and
    result.json.
    """
    from lifelike.outputs import prepare_output, write_outputs
    from lifelike.pipeline import STAGES, ReconstructOptions, reconstruct as run

    _setup_logging(quiet or json_output, verbose)
    try:
        options = ReconstructOptions(face=face, stride=stride, vertex_budget=vertex_budget, max_pixels=max_pixels,
                                     bomb_pixels=bomb_pixels, seed=seed)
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
        typer.echo(f"wrote {output}/ (character.glb, character.obj, result.json, pictures) in "
                   f"{sum(result['seconds'].values()):.1f} s")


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
    reconstruct(photo=photo, output=output, force=force, face=0, stride=None, vertex_budget=300_000,
                max_pixels=40_000_000, bomb_pixels=250_000_000, seed=0, quiet=quiet, json_output=False, verbose=False)
    typer.echo(f"results: {output.resolve()}")
    typer.echo(f"  open {output / 'character.glb'} in Blender or any glTF viewer; landmarks.png and lighting.png show the fit")


# ---- more commands: each engineer adds one function below this line (lazy imports inside) ----


def main() -> None:
    """Console-script entry point."""
    try:
        app()
    except LifelikeError as error:  # raised outside a command's own handler
        typer.echo(f"error: {error}", err=True)
        sys.exit(error.exit_code)


if __name__ == "__main__":
    main()
