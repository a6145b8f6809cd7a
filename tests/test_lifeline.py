"""kill -9 of `peac extract --jobs 2` takes its worker processes with it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from tests.fakedata import write_fake_dataset
from tests.test_extract import write_config

REPO = Path(__file__).parents[1]
JOBS_SCRIPT = """
import sys
from peac.extract import extract_dataset
from tests.test_extract import TinyExtractor
extract_dataset(sys.argv[1], sys.argv[2], jobs=2, feature_config_path=sys.argv[3], extractor_factory=TinyExtractor, progress=False)
"""


def _gone_within(procs: list[psutil.Process], seconds: float) -> list[psutil.Process]:
    _, alive = psutil.wait_procs(procs, timeout=seconds)
    for p in alive:  # do not leave them behind, whatever the test says
        p.kill()
    return alive


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="parent-death signal is Linux's")
@pytest.mark.slow
def test_killed_parent_takes_its_workers_with_it(tmp_path):
    root = write_fake_dataset(tmp_path / "data", instances={1: 2}, n_frames=40, size=(64, 48))
    cfg = write_config(tmp_path / "features.toml", variant=0)
    cache = tmp_path / "cache"
    env = dict(os.environ, PEAC_TEST_FRAME_DELAY_S="0.2")
    parent = subprocess.Popen([sys.executable, "-c", JOBS_SCRIPT, str(root), str(cache), str(cfg)], cwd=REPO, env=env)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(list(cache.rglob(".*.tmp"))) < 2:  # both workers are writing
        time.sleep(0.05)
    children = psutil.Process(parent.pid).children(recursive=True)
    assert len(list(cache.rglob(".*.tmp"))) == 2 and len(children) >= 2
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    assert _gone_within(children, 10) == []


def test_without_the_kernel_signal_a_worker_notices_it_was_orphaned(tmp_path):
    child_code = (
        "import sys, time\n"
        "import peac.lifeline as lifeline\n"
        "lifeline._set_pdeathsig = lambda sig: False\n"
        "lifeline.die_with_parent(int(sys.argv[1]), poll_s=0.05)\n"
        "print('armed', flush=True)\n"
        "time.sleep(120)\n"
    )
    parent_code = (
        "import os, subprocess, sys, time\n"
        f"child = subprocess.Popen([sys.executable, '-c', {child_code!r}, str(os.getpid())], stdout=sys.stdout)\n"
        "print(child.pid, flush=True)\n"
        "time.sleep(120)\n"
    )
    env = dict(os.environ, PYTHONPATH=str(REPO))
    parent = subprocess.Popen([sys.executable, "-c", parent_code], stdout=subprocess.PIPE, text=True, env=env)
    child = psutil.Process(int(parent.stdout.readline()))
    assert parent.stdout.readline().strip() == "armed"
    parent.kill()
    parent.wait()
    assert _gone_within([child], 10) == []
