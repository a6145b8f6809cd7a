"""The typer application and the decorator every command is registered with.

Commands live one per module in ``cli/commands/``; each registers itself with
``@command()``. The decorator turns a ``PeacError`` (or an OS error such as a full
disk) into one line on stderr and a non-zero exit code, never a traceback; every
message is printed by ``fail``, which escapes control characters (``one_line``); Ctrl-C and
SIGTERM (``peac.interrupts``) become one line and exit code 130 or 143.
"""

from __future__ import annotations

import functools
import sys
import unicodedata

import typer
from rich.console import Console

from peac import __version__
from peac.diskfull import full_disk_error, is_full
from peac.errors import PeacError
from peac.interrupts import MESSAGES, exit_code, said
from peac.progress import set_quiet

app = typer.Typer(
    name="peac",
    help="Benchmark toolkit for robot perceptual adaptation (ROPA) on the PEAC dataset.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)


def _width(stream) -> int | None:
    """The terminal's width, or a wide page for piped output (logs, files, tests)."""
    # Off a terminal rich assumes 80 columns and squeezes tables into ellipses.
    return None if stream.isatty() else 200


console = Console(width=_width(sys.stdout))
err_console = Console(stderr=True, width=_width(sys.stderr))


def one_line(text: str) -> str:
    """``text`` with every control character (a newline in a path, say) escaped, so a message stays one line."""
    return "".join(_escape(c) if unicodedata.category(c) in _UNPRINTABLE else c for c in text)


_UNPRINTABLE = {"Cc", "Cs", "Zl", "Zp"}  # controls, lone surrogates (undecodable bytes of a name), line breaks


def _escape(c: str) -> str:
    if c in "\n\r\t":
        return {"\n": "\\n", "\r": "\\r", "\t": "\\t"}[c]
    code = ord(c)
    if 0xDC80 <= code <= 0xDCFF:  # os.fsdecode's stand-in for the undecodable byte code - 0xDC00
        return f"\\x{code - 0xDC00:02x}"
    return f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}"


def fail(message: str, code: int = 2) -> typer.Exit:
    """Print ``error: message`` on stderr, in one line, and return the Exit to raise."""
    err_console.print(f"error: {one_line(message)}", markup=False, emoji=False, highlight=False, soft_wrap=True)
    if message == MESSAGES.get(code):
        said(code)  # so the entry point does not print it again
    return typer.Exit(code)


def command(*args, group: typer.Typer | None = None, **kwargs):
    """``app.command`` (or ``group.command`` for a subcommand) plus one-line error handling."""

    def decorate(fn):
        @functools.wraps(fn)
        def wrapper(*a, **k):
            try:
                return fn(*a, **k)
            except PeacError as exc:
                raise fail(str(exc), exc.exit_code) from None
            except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (peac.interrupts)
                code = exit_code(exc)
                raise fail(MESSAGES[code], code) from None
            except MemoryError:
                raise fail("out of memory; free some or raise the limit (`ulimit -v`) and rerun", 2) from None
            except OSError as exc:
                if is_full(exc):  # a writer that did not name its file: found where the error was raised
                    raise fail(str(full_disk_error(exc)), 2) from None
                where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
                raise fail(f"{where}{exc.strerror or exc}", 1) from None

        return (group or app).command(*args, **kwargs)(wrapper)

    return decorate


def _version(value: bool):
    if value:
        typer.echo(f"peac {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version and exit."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Draw no progress bars (they show only on a terminal anyway)."),
):
    """Benchmark toolkit for robot perceptual adaptation (ROPA) on the PEAC dataset."""
    set_quiet(quiet)
