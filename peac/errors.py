"""The one exception type the command line turns into a one-line message."""

from __future__ import annotations

# What the command line says on Ctrl-C, wherever it lands (exit code 130).
INTERRUPTED = "interrupted; rerun the same command to resume"


class PeacError(Exception):
    """A problem with the user's input or environment, worded for the user.

    The message is one line and names the file it concerns. The command line prints
    it without a traceback and exits with ``exit_code``.
    """

    exit_code = 2

    def __init__(self, message: str, *, path: object | None = None, exit_code: int | None = None):
        text = " ".join(str(message).split())
        if path is not None:
            text = f"{path}: {text}"
        super().__init__(text)
        if exit_code is not None:
            self.exit_code = exit_code
