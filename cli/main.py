"""Entry point of the ``peac`` console script; importing it registers every command.

The toolkit's imports take a second or two, and a Ctrl-C in that second must end like
one anywhere else (one line, exit code 130), so they are guarded here.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys

from peac.errors import INTERRUPTED


def load_commands() -> None:
    """Import every module in ``cli/commands`` so each registers its command."""
    for mod in sorted(pkgutil.iter_modules(peac.cli.commands.__path__), key=lambda m: m.name):
        importlib.import_module(f"peac.cli.commands.{mod.name}")


class _Interrupts:
    """Ctrl-C that Python swallowed (raised inside a callback it only reports as "ignored")."""

    def __init__(self):
        self.swallowed = False
        self._default = sys.unraisablehook

    def hook(self, unraisable) -> None:
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            self.swallowed = True
        else:
            self._default(unraisable)


def _interrupted() -> None:
    print(f"error: {INTERRUPTED}", file=sys.stderr, flush=True)
    sys.exit(130)


_interrupts = _Interrupts()
sys.unraisablehook = _interrupts.hook
try:
    import peac.cli.commands
    from peac.cli.app import app, interrupt_reported  # ``from peac.cli.main import app``: every command registered

    load_commands()
except KeyboardInterrupt:
    _interrupted()


def main() -> None:
    interrupts = _interrupts
    try:
        load_commands()
        app(prog_name="peac")
    except KeyboardInterrupt:
        _interrupted()
    except SystemExit as exc:
        # typer ends a Ctrl-C outside a command's body (while parsing, say) with a silent exit 130
        if exc.code == 130 and not interrupt_reported():
            _interrupted()
        if interrupts.swallowed and exc.code != 130:
            _interrupted()
        raise
    if interrupts.swallowed:
        _interrupted()


if __name__ == "__main__":
    main()
