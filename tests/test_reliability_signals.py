"""SIGTERM is an interruption like Ctrl-C (one line, exit 143, the same clean-up), handled in one
place (``peac.interrupts``, installed by the entry point); a signal that lands once the command's
outcome is decided never ends the process silently or with a traceback."""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from peac import interrupts
from tests.test_reliability_cli import eval_waiting_on_its_run_json

REPO = Path(__file__).resolve().parents[1]
TERMINATED = "error: terminated; rerun the same command to resume"
INTERRUPTED = "error: interrupted; rerun the same command to resume"


@pytest.fixture
def handlers():
    """The test process's own signal handlers, put back after a test installs peac's."""
    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    yield
    for sig, handler in saved.items():
        signal.signal(sig, handler)


def _sleep(ready):
    ready.set()
    time.sleep(60)


def test_sigterm_raises_terminated_and_stops_the_workers(handlers):
    interrupts.install()
    contexts = [mp.get_context(how) for how in ("spawn", "fork")]  # fork: the handler inherited
    ready = [ctx.Event() for ctx in contexts]
    workers = [ctx.Process(target=_sleep, args=(r,)) for ctx, r in zip(contexts, ready)]
    for worker in workers:
        worker.start()
    for r in ready:  # running their own code: a signal landing between fork and exec is another matter
        assert r.wait(60)
    with pytest.raises(interrupts.Terminated):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)  # the handler raises here, at once
    for worker in workers:
        worker.join(10)
        assert worker.exitcode == -signal.SIGTERM
    assert interrupts.received() == 143
    assert isinstance(interrupts.Terminated(), KeyboardInterrupt)  # every Ctrl-C clean-up runs on it too


def _peac(code: str, *args, **kw) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen([sys.executable, "-c", code, *map(str, args)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env=env, cwd=REPO, **kw)


# The command line, with a signal landing at a chosen moment.
_AT = """
import os, signal, sys, time
moment, sys.argv = sys.argv[1], ["peac"] + sys.argv[2:]
import peac.cli.main
from peac.cli.app import command
class Late:
    # Python tearing down its last modules, past the command's last word (where it has put back
    # the default handlers: a Ctrl-C there used to end the process with 130 and no message)
    def __del__(self, kill=os.kill, pid=os.getpid(), sig=signal.SIGINT, sleep=time.sleep):
        kill(pid, sig)
        sleep(0.5)

if moment == "exit":
    import builtins
    builtins._late = Late()

@command("wait")
def wait():  # a long command whose clean-up hangs: the second signal lands there
    try:
        print("ready", flush=True)
        time.sleep(30)
    finally:
        time.sleep(30)

peac.cli.main.main()
"""


@pytest.mark.slow  # a whole command line in a new interpreter: about 5 s on a busy machine
def test_a_ctrl_c_while_python_exits_never_ends_it_silently_with_130(tmp_path):
    proc = _peac(_AT, "exit", "methods")
    out, err = proc.communicate(timeout=120)
    assert (proc.returncode, err.decode()) == (0, "")
    assert out


@pytest.mark.slow
@pytest.mark.parametrize("sig, code, line", [(signal.SIGTERM, 143, TERMINATED), (signal.SIGINT, 130, INTERRUPTED)])
def test_a_second_signal_ends_a_hanging_clean_up_with_one_line(sig, code, line):
    proc = _peac(_AT, "command", "wait")
    assert proc.stdout.readline() == b"ready\n"
    proc.send_signal(sig)
    time.sleep(0.5)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=20)
    assert (proc.returncode, err.decode()) == (code, line + "\n")


@pytest.mark.slow
def test_sigterm_while_eval_runs_is_one_line_and_exit_143(tmp_path):
    proc, writer = eval_waiting_on_its_run_json(tmp_path)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    os.close(writer)
    assert (proc.returncode, err.decode()) == (143, TERMINATED + "\n")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
