"""Progress bars: on stderr, drawn only on a terminal, silenced by ``peac --quiet``."""

from __future__ import annotations

import io
import multiprocessing
import os
import pty
import select
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from peac import progress
from ropa import ROPA
from tests.fakedata import write_fake_dataset

REPO = Path(__file__).parents[1]
PEAC = [sys.executable, "-c", "from peac.cli.main import main; main()"]


class FakeTerminal(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.fixture(autouse=True)
def _not_quiet():
    progress.set_quiet(False)
    yield
    progress.set_quiet(False)


def _terminal(monkeypatch) -> FakeTerminal:
    """stderr replaced by a terminal that keeps what was drawn on it (in the test's body:
    pytest sets its own stderr again between a fixture's setup and the test)."""
    term = FakeTerminal()
    monkeypatch.setattr(sys, "stderr", term)
    monkeypatch.setenv("TERM", "xterm")
    return term


def _run_on_pty(args: list[str], cwd: Path) -> tuple[int, bytes, bytes]:
    """Run with stderr on a pseudo-terminal (stdout a pipe); return code, stdout, what the terminal got."""
    master, slave = pty.openpty()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("TTY_", "FORCE_COLOR", "NO_COLOR"))}
    env.update(TERM="xterm", COLUMNS="120")
    proc = subprocess.Popen(args, cwd=cwd, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=slave)
    os.close(slave)
    seen = bytearray()
    while True:
        ready, _, _ = select.select([master], [], [], 60)
        if not ready:
            proc.kill()
            break
        try:
            chunk = os.read(master, 65536)
        except OSError:  # the child closed the terminal
            break
        if not chunk:
            break
        seen += chunk
    out = proc.stdout.read()
    proc.wait(timeout=60)
    os.close(master)
    return proc.returncode, out, bytes(seen)


def test_nothing_is_drawn_off_a_terminal(capsys):
    with progress.progress_bar(True, "working", 3, unit="frames") as bar:
        for _ in progress.track(range(3), "inner"):
            bar.advance()
    assert list(progress.track([1, 2], "items")) == [1, 2]
    captured = capsys.readouterr()
    assert captured.err == "" and captured.out == ""


def test_a_terminal_gets_the_bar_and_nested_bars_share_it(monkeypatch):
    terminal = _terminal(monkeypatch)
    with progress.progress_bar(True, "outer work", 2, unit="frames") as bar:
        for _ in progress.track(range(2), "inner loop"):  # a second live display would raise in rich
            pass
        bar.advance(2)
    drawn = terminal.getvalue()
    assert "outer work" in drawn and "inner loop" in drawn and "2/2 frames" in drawn
    assert progress._live is None  # the display ends with the outermost bar


def test_quiet_and_disabled_bars_draw_nothing(monkeypatch):
    terminal = _terminal(monkeypatch)
    with progress.progress_bar(False, "not asked for", 2):
        pass
    progress.set_quiet(True)
    with progress.progress_bar(True, "quiet", 2) as bar:
        bar.advance()
    assert list(progress.track(range(2), "quiet loop")) == [0, 1]
    assert terminal.getvalue() == ""


def test_ropa_shows_its_iterations_through_the_callers_wrapper(monkeypatch):
    terminal = _terminal(monkeypatch)
    rng = np.random.default_rng(0)
    X = rng.normal(size=(60, 4)).astype(np.float32)
    y = (X[:, 0] > 0).astype(int)
    E = rng.uniform(size=(60, 1))
    layout = [("A", "color", 2), ("B", "depth", 2)]
    quiet = ROPA(max_iter=5).fit(X, y, E, modalities=layout)
    assert terminal.getvalue() == ""
    shown = ROPA(max_iter=5, verbose=progress.track).fit(X, y, E, modalities=layout)
    assert "Algorithm 1" in terminal.getvalue()
    np.testing.assert_array_equal(quiet.decision_function(X, E), shown.decision_function(X, E))


@pytest.fixture(scope="module")
def small_root(tmp_path_factory):
    return write_fake_dataset(tmp_path_factory.mktemp("progress") / "data", instances={1: 2, 2: 1, 3: 1}, n_frames=3, size=(32, 24))


@pytest.mark.slow
def test_check_draws_on_a_terminal_only_and_never_on_stdout(small_root, tmp_path):
    code, out, seen = _run_on_pty(PEAC + ["check", str(small_root)], REPO)
    assert code == 0 and b"checking instances" in seen
    assert b"checking instances" not in out and b"\r" not in out

    piped = subprocess.run(PEAC + ["check", str(small_root)], cwd=REPO, capture_output=True, timeout=120)
    assert piped.returncode == 0 and b"ok:" in piped.stdout
    assert piped.stderr == b""  # a log gets no carriage-return updates


@pytest.mark.slow
def test_quiet_silences_the_terminal(small_root):
    code, out, seen = _run_on_pty(PEAC + ["--quiet", "check", str(small_root)], REPO)
    assert code == 0 and b"ok:" in out
    assert b"checking instances" not in seen and b"\r" not in seen


def _draws_in_a_worker(_) -> bool:
    sys.stderr = FakeTerminal()
    return progress.showing()


def test_worker_processes_draw_nothing(monkeypatch):
    _terminal(monkeypatch)
    assert progress.showing()
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(1) as pool:
        assert pool.map(_draws_in_a_worker, [0]) == [False]
