"""Progress of long work: one helper, always on stderr, drawn only on a terminal.

Every long loop of peac reports here, so a log file or a pipe gets no carriage-return
updates (stdout keeps only the tables and results), and ``peac --quiet`` silences every
bar at once. rich draws one live display at a time, so a bar opened while another shows
(the SRAL iterations inside "training") joins it as another line; a transient bar leaves
when its work is done, a lasting one stays on the screen until the outermost bar closes.

``ropa`` draws nothing itself (it imports no peac): pass :func:`track` as its
``verbose`` wrapper to see its data passes and iterations.
"""

from __future__ import annotations

import multiprocessing
import sys
import threading
from typing import Iterable, Iterator, TypeVar

from rich.console import Console
from rich.progress import (
    BarColumn,
    DownloadColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
    TransferSpeedColumn,
)
from rich.text import Text

T = TypeVar("T")

BYTES = "bytes"  # the unit that shows sizes and a transfer rate instead of a count

_quiet = False
_lock = threading.RLock()
_live: Progress | None = None  # the one display, while any bar is open
_open = 0


def set_quiet(quiet: bool = True) -> None:
    """Draw no bar from now on (``peac --quiet``); ``False`` restores the default."""
    global _quiet
    _quiet = bool(quiet)


def showing(requested: bool = True) -> bool:
    """Whether a bar asked for would be drawn: not quiet, stderr is a terminal, and this is
    not a worker process (its parent's bar counts its work; two would fight for the lines)."""
    if not requested or _quiet or multiprocessing.parent_process() is not None:
        return False
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):  # replaced by an object without isatty, or closed
        return False


class _Amount(ProgressColumn):
    """``12/40 frames`` for a count; sizes and the rate for bytes."""

    def __init__(self):
        super().__init__()
        self._count, self._size, self._rate = MofNCompleteColumn(), DownloadColumn(), TransferSpeedColumn()

    def render(self, task) -> Text:
        unit = task.fields.get("unit", "")
        if unit == BYTES:
            return Text.assemble(self._size.render(task), " ", self._rate.render(task))
        text = self._count.render(task)
        if unit:
            text.append(f" {unit}")
        return text


class Bar:
    """One line of progress; every method does nothing when the bar is not drawn."""

    def __init__(self, progress: Progress | None = None, task=None, transient: bool = False):
        self._progress, self._task, self._transient = progress, task, transient

    def advance(self, n: float = 1) -> None:
        if self._progress is not None:
            self._progress.advance(self._task, n)

    def update(self, completed: float) -> None:
        if self._progress is not None:
            self._progress.update(self._task, completed=completed)

    def describe(self, text: str) -> None:
        if self._progress is not None:
            self._progress.update(self._task, description=text)

    def close(self) -> None:
        global _live, _open
        progress, self._progress = self._progress, None
        if progress is None:
            return
        with _lock:
            if self._transient:
                progress.remove_task(self._task)
            _open -= 1
            if _open == 0:
                progress.stop()
                _live = None

    def __enter__(self) -> "Bar":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def progress_bar(enabled: bool, description: str, total: float | None = None, *, unit: str = "",
                 transient: bool = False, completed: float = 0) -> Bar:
    """A bar of ``total`` steps (None: unknown), drawn when ``enabled`` and :func:`showing`.

    Use it as a context manager, or call ``close()``; ``unit`` follows the count
    (``"frames"``), or is :data:`BYTES` for sizes and a rate.
    """
    global _live, _open
    if not showing(enabled):
        return Bar()
    with _lock:
        if _live is None:
            _live = Progress(
                TextColumn("{task.description:<32}"), BarColumn(), _Amount(), TimeElapsedColumn(), TimeRemainingColumn(),
                console=Console(stderr=True), transient=transient,
            )
            _live.start()
            _open = 0
        _open += 1
        return Bar(_live, _live.add_task(description, total=total, completed=completed, unit=unit), transient)


def track(iterable: Iterable[T], description: str, total: float | None = None, *, enabled: bool = True,
          unit: str = "", transient: bool = True) -> Iterable[T]:
    """``iterable`` itself, advancing a bar by one per item when one is drawn.

    Its first three arguments are what ``ropa`` passes to the wrapper it is given.
    """
    if not showing(enabled):
        return iterable
    if total is None:
        try:
            total = len(iterable)  # type: ignore[arg-type]
        except TypeError:
            total = None
    return _tracked(iterable, description, total, unit, transient)


def _tracked(iterable: Iterable[T], description: str, total, unit: str, transient: bool) -> Iterator[T]:
    with progress_bar(True, description, total, unit=unit, transient=transient) as bar:
        for item in iterable:
            yield item
            bar.advance()
