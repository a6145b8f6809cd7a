"""Ctrl-C and SIGTERM end a command alike: one line, nothing half-written, exit 130 or 143.

SIGTERM (``timeout``, ``docker stop``, a batch scheduler's kill) raises ``Terminated``, a
``KeyboardInterrupt``, so every clean-up that runs on Ctrl-C (a staged folder removed, a
temporary file unlinked, a worker pool shut down) runs on it too. It is passed on to the
command's worker processes, which a terminal's Ctrl-C reaches by itself (it goes to the
whole process group; SIGTERM to one process). Only the first signal interrupts: a second one
during the clean-up ends the process at once, with the same line.

``install`` is called by the command line's entry point; ``settle`` once the command's outcome
is decided, so that a late signal cannot end the process while Python shuts down (where it
would die silently with 130: Python restores the default handlers before it exits).
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys

from peac.errors import INTERRUPTED

TERMINATED = "terminated; rerun the same command to resume"
EXIT_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}
MESSAGES = {130: INTERRUPTED, 143: TERMINATED}


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where a Ctrl-C would be."""


_state: dict = {"signal": None, "said": False, "pid": None}


def install() -> None:
    """Ctrl-C and SIGTERM raise in the main thread (first call of a command-line process)."""
    _state.update(signal=None, said=False, pid=os.getpid())
    for sig in EXIT_CODES:
        signal.signal(sig, _on_signal)


def settle() -> None:
    """From here on the process ignores Ctrl-C and SIGTERM: its outcome is decided."""
    for sig in EXIT_CODES:
        signal.signal(sig, signal.SIG_IGN)


def received() -> int | None:
    """The exit code of the interruption this process received (130, 143), or None."""
    return EXIT_CODES.get(_state["signal"]) if _state["signal"] is not None else None


def exit_code(exc: BaseException) -> int:
    """130 for Ctrl-C, 143 for SIGTERM."""
    return 143 if isinstance(exc, Terminated) or _state["signal"] == signal.SIGTERM else 130


def say(code: int) -> None:
    """Print the one line of an interruption (once per process)."""
    if not _state["said"]:
        print(f"error: {MESSAGES[code]}", file=sys.stderr, flush=True)
        _state["said"] = True


def said(code: int) -> None:
    """Record that the command line printed the interruption's line itself."""
    if code in MESSAGES:
        _state["said"] = True


def _on_signal(signum: int, frame) -> None:
    if os.getpid() != _state["pid"]:  # a forked worker inherited the handler: the default action there
        signal.signal(signum, signal.SIG_DFL)
        os.kill(os.getpid(), signum)
        return
    if _state["signal"] is not None:  # interrupted already: this one ends the clean-up too
        code = EXIT_CODES[_state["signal"]]
        say(code)
        os._exit(code)
    _state["signal"] = signum
    if signum == signal.SIGTERM:
        for child in multiprocessing.active_children():  # workers, which the signal did not reach
            child.terminate()
        raise Terminated()
    raise KeyboardInterrupt()
