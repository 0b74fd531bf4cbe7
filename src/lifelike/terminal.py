"""What the CLI shows on a terminal while it works: the stage bar, a spinner, the batch bar.

Kept apart from :mod:`lifelike.cli` so that the commands read as what they run; every display
writes to stderr and stays silent when quiet or not on a terminal (log files get no bars).
"""

from __future__ import annotations

import json
import sys

import typer

__all__ = ["StageProgress", "Working", "BatchView", "stop_working"]

_state: dict = {"working": None}


def stop_working() -> None:
    """Stop the spinner of the running command, if any (before an error line is printed)."""
    if _state["working"] is not None:
        _state["working"].stop()


class StageProgress:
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


class Working:
    """A rich spinner on stderr while a job without stages runs (nothing when quiet or not a TTY)."""

    def __init__(self, quiet: bool, text: str):
        self._status = None
        if not quiet and sys.stderr.isatty():
            from rich.console import Console

            self._status = Console(stderr=True).status(text)

    def start(self) -> "Working":
        if self._status is not None:
            self._status.start()
        _state["working"] = self
        return self

    def stop(self) -> None:
        if self._status is not None:
            self._status.stop()
            self._status = None


class BatchView:
    """Batch progress: a rich bar on a terminal (stderr), JSON lines on stdout with --json."""

    def __init__(self, json_lines: bool, quiet: bool, spell=lambda message, parameters: message):
        from rich.console import Console

        self.json_lines = json_lines
        self.spell = spell  # (message, parameters) -> the message as the user's interface names them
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
            error = self.spell(state.last.error, state.last.error_parameters)
            error = error if state.last.input in error else f"{state.last.input}: {error}"
            self.console.print(f"failed: {error}", markup=False, highlight=False, soft_wrap=True)
        if self.bar is not None:
            if self.task is None:
                self.bar.start()
                self.task = self.bar.add_task("batch", total=state.total, completed=state.skipped, failed=0, rate=0.0)
            self.bar.update(self.task, completed=state.skipped + state.done, failed=state.failed, rate=state.rate)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()
