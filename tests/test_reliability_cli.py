"""The command line under interruption: one line, exit 130, at any point, imports included."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import peac.cli.main

INTERRUPTED = "error: interrupted; rerun the same command to resume"
REPO = Path(__file__).resolve().parents[1]


def test_ctrl_c_while_the_commands_load_is_one_line(monkeypatch, capsys):
    def interrupted():
        raise KeyboardInterrupt

    monkeypatch.setattr(peac.cli.main, "load_commands", interrupted)
    monkeypatch.setattr(sys, "argv", ["peac", "eval", "--help"])
    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        with pytest.raises(SystemExit) as exit_:
            peac.cli.main.main()
    finally:  # main() takes over both signals for the rest of a process's life
        for sig, handler in saved.items():
            signal.signal(sig, handler)
    assert exit_.value.code == 130
    assert capsys.readouterr().err == INTERRUPTED + "\n"


# A real SIGINT, sent by the process to itself the moment it starts importing pandas.
_SIGINT_MID_IMPORT = """
import os, signal, sys
class Bang:
    def find_spec(self, name, path=None, target=None):
        if name == "pandas":
            os.kill(os.getpid(), signal.SIGINT)
sys.meta_path.insert(0, Bang())
sys.argv = ["peac"] + sys.argv[1:]
import peac.cli.main
peac.cli.main.main()
"""


def _deliverable_sigint() -> None:
    """In the child before exec: Ctrl-C as a terminal delivers it (default action, unblocked),
    whatever the test runner's own process had set, since dispositions and masks are inherited."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def _peac(args, tmp_path, code=None):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    head = ["-c", code] if code else ["-m", "peac.cli.main"]
    return subprocess.Popen([sys.executable, *head, *map(str, args)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env=env, cwd=tmp_path, preexec_fn=_deliverable_sigint)


def test_ctrl_c_while_python_imports_the_toolkit(tmp_path):
    proc = _peac(["eval", "--run", tmp_path, "--cache", tmp_path, "--out", tmp_path / "r"], tmp_path, _SIGINT_MID_IMPORT)
    out, err = proc.communicate(timeout=120)
    assert (proc.returncode, err.decode()) == (130, INTERRUPTED + "\n")


# read(2)'s number, for /proc/PID/syscall
READ_SYSCALL = {"x86_64": 0, "aarch64": 63}.get(os.uname().machine)


def eval_waiting_on_its_run_json(tmp_path):
    """A `peac eval` blocked in read() on its run.json (a FIFO nobody writes), and the FIFO's write end."""
    run = tmp_path / "run"
    run.mkdir()
    os.mkfifo(run / "run.json")
    proc = _peac(["eval", "--run", run, "--cache", tmp_path, "--out", tmp_path / "r"], tmp_path)
    deadline = time.monotonic() + 120
    while True:  # opening the write end succeeds once eval has opened the read end
        try:
            writer = os.open(run / "run.json", os.O_WRONLY | os.O_NONBLOCK)
            break
        except OSError:
            assert time.monotonic() < deadline and proc.poll() is None, "eval never opened run.json"
            time.sleep(0.05)
    # then wait until it is inside read(): CPython runs a signal's Python handler between
    # bytecodes, so a signal that lands after open() but before the read() call starts is
    # handled only when read() returns, which here is never
    while _syscall(proc.pid) not in (READ_SYSCALL, None):
        assert time.monotonic() < deadline and proc.poll() is None, "eval never read run.json"
        time.sleep(0.01)
    return proc, writer


def _syscall(pid: int) -> int | None:
    """The number of the system call process ``pid`` is blocked in; None where it cannot be told."""
    if READ_SYSCALL is None:
        return None
    try:
        field = Path(f"/proc/{pid}/syscall").read_text().split()[0]
    except (OSError, IndexError):
        return None
    return int(field) if field.lstrip("-").isdigit() else -1  # "running": not in a system call


@pytest.mark.slow
def test_ctrl_c_while_eval_runs(tmp_path):
    proc, writer = eval_waiting_on_its_run_json(tmp_path)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    os.close(writer)
    assert (proc.returncode, err.decode()) == (130, INTERRUPTED + "\n")

