"""Entry point of the ``peac`` console script; importing it registers every command.

The toolkit's imports take a second or two, and a Ctrl-C in that second must end like
one anywhere else (one line, exit code 130), so they are guarded here. ``main`` handles
Ctrl-C and SIGTERM alike for the whole command (``peac.interrupts``).
"""

from __future__ import annotations

import importlib
import pkgutil
import sys

from peac import interrupts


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


def _interrupted(code: int = 130) -> None:
    interrupts.say(code)
    sys.exit(code)


_interrupts = _Interrupts()
sys.unraisablehook = _interrupts.hook
try:
    import peac.cli.commands
    from peac.cli.app import app  # ``from peac.cli.main import app``: every command registered

    load_commands()
except KeyboardInterrupt:
    _interrupted()


def main() -> None:
    interrupts.install()  # Ctrl-C and SIGTERM: one line, exit 130 or 143, wherever they land
    code: int | str | None = 0
    try:
        try:
            load_commands()
            app(prog_name="peac")
        except SystemExit as exc:
            code = exc.code
        except KeyboardInterrupt as exc:
            code = interrupts.exit_code(exc)
    except KeyboardInterrupt as exc:  # the one interruption, landing in the handlers above
        code = interrupts.exit_code(exc)
    interrupts.settle()  # decided: a late signal must not end the process silently while Python exits
    if interrupts.received() is not None:  # typer ends one outside a command's body with a silent 130
        code = interrupts.received()
    elif _interrupts.swallowed:  # a Ctrl-C that Python reported as "ignored"
        code = 130
    if code in interrupts.MESSAGES:
        interrupts.say(code)
    sys.exit(code)


if __name__ == "__main__":
    main()
