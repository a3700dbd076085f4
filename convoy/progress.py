"""A progress bar for long commands: rich on a terminal, nothing otherwise (callers log lines)."""

from __future__ import annotations

import sys


class ProgressBar:
    """``total`` steps under ``desc``, with cells done, time left and a free-text ``info`` field."""

    def __init__(self, total: int, desc: str, completed: int = 0, transient: bool = True) -> None:
        self.bar = None
        if sys.stderr.isatty():
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self.bar = Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeRemainingColumn(),
                TextColumn("{task.fields[info]}"),
                transient=transient,
            )
            self.bar.start()
            self.task = self.bar.add_task(desc, total=total, completed=completed, info="")

    @property
    def shown(self) -> bool:
        return self.bar is not None

    def advance(self, info: str = "") -> None:
        if self.bar is not None:
            self.bar.update(self.task, advance=1, info=info)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()
