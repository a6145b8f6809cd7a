"""Run and report folders: train and eval never delete what they did not write, build the new
version beside the old one and swap it in whole, never cross a file system, refuse the folder
they run in, and names read from files stay single path components."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from peac import atomic
from peac.baselines.registry import load_method
from peac.cli.main import app
from peac.errors import PeacError
from peac.experiment import train as train_module
from peac.experiment.evaluation import evaluate
from peac.experiment.runs import read_run
from peac.experiment.sweep import sweep
from peac.experiment.train import train
from peac.interrupts import Terminated
from tests.test_experiment import EVERY_MODALITY, small_config, toys, write_cache  # noqa: F401  (toys: a fixture)

REPO = Path(__file__).resolve().parents[1]


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


@pytest.fixture
def cache(tmp_path, toys):  # noqa: F811
    return write_cache(tmp_path / "cache")


def _train(cache_dir, run, *extra, methods=("Toy",), **kw):
    return train(cache_dir, run, small_config(*extra), methods=list(methods), progress=False, **kw)


def _lines(output: str) -> list[str]:
    return [line for line in output.splitlines() if line.strip()]


# --- 1. train deletes nothing it did not write ----------------------------------------------------
def test_retrain_keeps_files_it_did_not_write(tmp_path, cache):
    run = tmp_path / "run"
    _train(cache, run)
    first = (run / "models" / "Toy" / "method.json").read_bytes()
    mine = {"notes.md": b"my notes", "models/Toy/README.txt": b"how I trained it",
            "sweep/figures/fig7_sweep.png": b"\x89PNG mine", "sweep/my_grid.csv": b"a,b\n"}
    for rel, data in mine.items():
        (run / rel).parent.mkdir(parents=True, exist_ok=True)
        (run / rel).write_bytes(data)
    _train(cache, run, "methods.Toy.alpha=0.3")
    for rel, data in mine.items():
        assert (run / rel).read_bytes() == data, rel
    assert (run / "models" / "Toy" / "method.json").read_bytes() != first  # the model itself is the new one
    assert "models/Toy/README.txt" not in read_run(run)["files"]
    # a method this run does not train loses its model files, and only those
    _train(cache, run, methods=("NeedsFile",))
    assert not (run / "models" / "Toy" / "method.json").exists()
    assert (run / "models" / "Toy" / "README.txt").read_bytes() == b"how I trained it"


@pytest.mark.slow
def test_train_with_the_sweep_inside_its_own_run_keeps_the_sweep(tmp_path):
    cfg = small_config("protocol.train_frames=60", "sweep.method='ROPA'", "sweep.alphas=[0.1]", "sweep.betas=[0.1]")
    cache_dir = write_cache(tmp_path / "cache", layout=EVERY_MODALITY)
    run = tmp_path / "run"
    sweep(cache_dir, run / "sweep", cfg, progress=False)
    given = _snapshot(run / "sweep")
    assert "sweep.json" in given and "figures/fig7_sweep.png" in given
    for _ in range(2):
        train(cache_dir, run, cfg, methods=["ROPA (CV)"], sweep=run / "sweep", progress=False)
        assert _snapshot(run / "sweep") == given
        assert read_run(run)["methods"]["ROPA (CV)"]["status"] == "trained"
    # the sweep is the user's (peac sweep wrote it): a retrain without it keeps it, and eval does not report it
    train(cache_dir, run, cfg, methods=["ROPA"], progress=False)
    assert _snapshot(run / "sweep") == given
    evaluate(run, cache_dir, tmp_path / "report", progress=False)
    results = json.loads((tmp_path / "report" / "results.json").read_text())
    assert results["sweep"] is None and not (tmp_path / "report" / "sweep.json").exists()


# --- 2. an interrupted retrain leaves the previous run whole ---------------------------------------
@pytest.mark.parametrize("signal_", [KeyboardInterrupt, Terminated])
def test_interrupted_retrain_leaves_the_previous_run_whole(tmp_path, cache, monkeypatch, signal_):
    run = tmp_path / "run"
    _train(cache, run, methods=("Toy", "NeedsFile"))
    (run / "notes.md").write_text("mine")
    before = _snapshot(run)
    real = train_module.fit_and_save

    def fit_then_interrupt(name, params, target, *a, **k):
        real(name, params, target, *a, **k)  # the new model is written (in the new run), then the signal
        raise signal_()

    monkeypatch.setattr(train_module, "fit_and_save", fit_then_interrupt)
    with pytest.raises(signal_):
        _train(cache, run, "methods.Toy.alpha=0.3", methods=("Toy", "NeedsFile"))
    assert _snapshot(run) == before
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".run.")] == []  # no stage, no lock left
    assert read_run(run)["methods"]["Toy"]["status"] == "trained"  # still a complete run
    load_method(run / "models" / "Toy", expected_hash=read_run(run)["feature_config_hash"])


# --- 3. one train per run folder --------------------------------------------------------------------
_HOLD_LOCK = """
import sys
from peac.lock import exclusive
with exclusive(sys.argv[1], "`peac train`", beside=True, option="--out"):
    print("locked", flush=True)
    sys.stdin.read()
"""


def test_a_second_train_into_the_same_run_is_refused(tmp_path, cache):
    run = tmp_path / "run"
    _train(cache, run)
    before = _snapshot(run)
    holder = subprocess.Popen([sys.executable, "-c", _HOLD_LOCK, str(run)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)})
    try:
        assert holder.stdout.readline() == b"locked\n"
        result = CliRunner().invoke(app, ["train", "--cache", str(cache), "--out", str(run), "--methods", "Toy",
                                          "--set", "protocol.train_frames=30", "--set", "methods.Toy.alpha=5"])
    finally:
        holder.communicate(b"", timeout=30)
    assert result.exit_code == 2
    lines = _lines(result.output)
    assert len(lines) == 1 and lines[0].startswith(f"error: {run.resolve()}: another `peac train` is writing here (pid {holder.pid} ")
    assert lines[0].endswith("); wait for it to finish, or give it another --out")
    assert _snapshot(run) == before
    _train(cache, run)  # the lock of a finished train is free again


def test_a_run_lock_is_removed_when_the_run_ends(tmp_path):
    from peac.lock import exclusive

    run = tmp_path / "run"
    with exclusive(run, "`peac train`", beside=True, option="--out") as path:
        assert path == tmp_path / ".run.lock" and path.is_file()
    assert not path.exists()
    # and while held it refuses a second writer (another open file, as another process's)
    with exclusive(run, "`peac train`", beside=True, option="--out"):
        with pytest.raises(PeacError, match="another `peac train` is writing here"):
            with exclusive(run, "`peac train`", beside=True, option="--out"):
                pass


# --- 4. a report folder holding another file system ----------------------------------------------
@pytest.fixture
def run(tmp_path, cache):
    _train(cache, tmp_path / "run")
    return tmp_path / "run"


def _fake_mount(monkeypatch, mount: Path):
    """``mount`` (and what lies under it) reported on another device, as a mount point is."""
    real = atomic._device

    def device(path):
        p = Path(os.path.abspath(path))
        return real(path) + 1 if p == mount or mount in p.parents else real(path)

    monkeypatch.setattr(atomic, "_device", device)


def test_eval_never_moves_or_deletes_a_mount_point_in_its_report(tmp_path, run, cache, monkeypatch):
    out = tmp_path / "report"
    disk = out / "disk"
    (disk / "deep").mkdir(parents=True)
    (disk / "deep" / "data.bin").write_bytes(b"on another disk")
    (out / "notes.md").write_text("mine")
    before = _snapshot(out)
    _fake_mount(monkeypatch, disk)
    result = CliRunner().invoke(app, ["eval", "--run", str(run), "--cache", str(cache), "--out", str(out)])
    assert result.exit_code == 2
    assert _lines(result.output)[-1] == (f"error: {disk}: is on another file system (a mount point?), which is never "
                                         "copied, moved or deleted; move it out of the folder, or write to another one")
    assert _snapshot(out) == before
    assert [p.name for p in tmp_path.iterdir() if ".new-" in p.name or ".old-" in p.name] == []


def test_removing_a_folder_never_crosses_into_another_file_system(tmp_path, monkeypatch):
    old = tmp_path / "old"
    (old / "disk" / "deep").mkdir(parents=True)
    (old / "disk" / "deep" / "data.bin").write_bytes(b"keep")
    (old / "mine.txt").write_text("ours")
    _fake_mount(monkeypatch, old / "disk")
    atomic.remove_tree(old)
    assert (old / "disk" / "deep" / "data.bin").read_bytes() == b"keep"
    assert not (old / "mine.txt").exists()


# --- 5. the current folder as --out --------------------------------------------------------------
@pytest.mark.parametrize("out", [".", ""])
def test_eval_and_train_into_the_current_folder_are_refused(tmp_path, run, cache, monkeypatch, out):
    here = tmp_path / "here"
    (here / "sub").mkdir(parents=True)
    (here / "sub" / "file.txt").write_text("x")
    monkeypatch.chdir(here)
    for args in (["eval", "--run", str(run), "--cache", str(cache), "--out", out],
                 ["train", "--cache", str(cache), "--out", out, "--methods", "Toy", "--set", "protocol.train_frames=30"]):
        result = CliRunner().invoke(app, args)
        assert result.exit_code == 2, result.output
        assert _lines(result.output) == ["error: .: holds the current folder; a folder written whole is built beside it and "
                                         "swapped in, so name a folder of its own (e.g. reports/NAME)"]
    assert sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*")
                  if "here" in p.parts) == ["here", "here/sub", "here/sub/file.txt"]
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".here")) == []


# --- 6. names read from files are single path components --------------------------------------------
def _tamper_method_name(run: Path, name: str) -> None:
    info = json.loads((run / "run.json").read_text())
    info["methods"] = {name: info["methods"]["Toy"]}
    info["method_order"] = [name]
    (run / "run.json").write_text(json.dumps(info))


@pytest.mark.parametrize("name", ["../../outside", "a/b", "..", ""])
def test_a_method_name_that_is_a_path_is_refused_by_eval_and_follow(tmp_path, run, cache, name):
    _tamper_method_name(run, name)
    (tmp_path / "outside").mkdir()
    before = _snapshot(tmp_path / "outside")
    for args in (["eval", "--run", str(run), "--cache", str(cache), "--out", str(tmp_path / "rep2")],
                 ["follow", "--run", str(run), "--out", str(tmp_path / "follow"), "--record", str(tmp_path / "rec")]):
        result = CliRunner().invoke(app, args)
        assert result.exit_code == 2, result.output
        assert _lines(result.output) == [f"error: {run / 'run.json'}: method name must be a plain file or folder name "
                                         f"(no '/', '\\' or '..'), not {name!r}"]
    assert _snapshot(tmp_path / "outside") == before
    assert not any((tmp_path / n).exists() for n in ("rep2", "follow", "rec"))


def test_fetch_url_with_encoded_slashes_cannot_leave_dest(tmp_path):
    dest = tmp_path / "a" / "dest"
    url = "http://127.0.0.1:9/files/..%2F..%2Fx.tar"
    result = CliRunner().invoke(app, ["fetch", "--url", url, "--dest", str(dest), "--retries", "0"])
    assert result.exit_code == 2
    assert _lines(result.output)[-1] == (f"error: {url}: the URL's file name must be a plain file or folder name "
                                         "(no '/', '\\' or '..'), not '../../x.tar'")
    assert list(tmp_path.iterdir()) == []  # refused before anything was made


# --- 8. what dead runs left beside a report -----------------------------------------------------------
def test_eval_removes_the_staging_folders_of_dead_evals_first(tmp_path):
    dead, alive = _dead_pid(), os.getpid()
    stale = [tmp_path / f".report.new-{dead}.abc12345", tmp_path / f".report.old-{dead}.xyz98765"]
    live = tmp_path / f".report.new-{alive}.live0000"
    (tmp_path / "report").mkdir()
    for folder in [*stale, live]:
        folder.mkdir()
        (folder / "table1.csv").write_text("half written")
    result = CliRunner().invoke(app, ["eval", "--run", str(tmp_path / "no-run"), "--cache", str(tmp_path),
                                      "--out", str(tmp_path / "report")])
    assert result.exit_code == 2 and "not a trained run" in result.output
    assert not any(p.exists() for p in stale)
    assert (live / "table1.csv").read_text() == "half written"


def test_a_swap_killed_between_its_renames_is_undone_by_the_next_run(tmp_path):
    target = tmp_path / "report"
    dead = _dead_pid()
    old, new = tmp_path / f".report.old-{dead}.aaaa1111", tmp_path / f".report.new-{dead}.bbbb2222"
    for folder, text in ((old, "previous"), (new, "next")):
        folder.mkdir()
        (folder / "table1.csv").write_text(text)
    atomic.clean_stale(target)
    assert (target / "table1.csv").read_text() == "previous"
    assert not old.exists() and not new.exists()


def test_stale_partials_of_dead_imports_synth_and_follow_only(tmp_path):
    dead, alive = _dead_pid(), os.getpid()
    for name in (f".instance_01.partial-{dead}", f".instance_02.partial-{alive}", f".scratch-{dead}", "instance_03"):
        (tmp_path / name).mkdir()
    atomic.remove_stale(tmp_path, ".instance_01.partial-")
    atomic.remove_stale(tmp_path, ".instance_*.partial-", wildcard=True)
    atomic.remove_stale(tmp_path, ".scratch-")
    assert sorted(p.name for p in tmp_path.iterdir()) == [f".instance_02.partial-{alive}", "instance_03"]


def test_fetch_removes_the_unpack_folders_of_dead_fetches(tmp_path):
    dest = tmp_path / "dest"
    dead = _dead_pid()
    stale, live = dest / f".x.unpack-{dead}.abcd1234", dest / f".x.unpack-{os.getpid()}.abcd1234"
    for folder in (stale, live):
        (folder / "scenario1").mkdir(parents=True)
    result = CliRunner().invoke(app, ["fetch", "--url", "http://127.0.0.1:9/x.tar", "--dest", str(dest), "--retries", "0"])
    assert result.exit_code == 2  # nothing listens there
    assert not stale.exists() and live.is_dir()


# --- 9 and 12: long report names; re-evaluating another run ------------------------------------------
def test_a_folder_name_of_250_characters_gets_a_staging_name_that_fits(tmp_path, run, cache):
    out = tmp_path / ("r" * 250)
    for text in ("first", "second"):
        with atomic.staged_folder(out, owned=lambda rel: True) as stage:
            (stage / "table1.csv").write_text(text)
    assert (out / "table1.csv").read_text() == "second"
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".r")) == []
    too_long = tmp_path / ("r" * 256)
    result = CliRunner().invoke(app, ["eval", "--run", str(run), "--cache", str(cache), "--out", str(too_long)])
    assert result.exit_code == 2
    assert _lines(result.output) == [f"error: {too_long}: the folder's name is too long for a file name (256 bytes, "
                                     f"at most 255): {'r' * 40!r}..."]


@pytest.mark.slow
def test_reevaluating_another_run_drops_the_old_runs_sweep(tmp_path):
    cfg = small_config("protocol.train_frames=60", "sweep.method='ROPA'", "sweep.alphas=[0.1]", "sweep.betas=[0.1]",
                       "report.weights_method='ROPA'")
    cache_dir = write_cache(tmp_path / "cache", layout=EVERY_MODALITY)
    sweep(cache_dir, tmp_path / "sweep", cfg, progress=False)
    train(cache_dir, tmp_path / "a", cfg, methods=["ROPA (CV)"], sweep=tmp_path / "sweep", progress=False)
    train(cache_dir, tmp_path / "b", cfg, methods=["ROPA"], progress=False)
    out = tmp_path / "report"
    evaluate(tmp_path / "a", cache_dir, out, progress=False)
    assert (out / "fig7_sweep.csv").is_file() and "Fig. 7" in (out / "report.md").read_text()
    (out / "notes.md").write_text("mine")
    evaluate(tmp_path / "b", cache_dir, out, progress=False)
    for name in ("fig7_sweep.csv", "fig7_sweep_folds.csv", "sweep.json", "figures/fig7_sweep.png"):
        assert not (out / name).exists(), name
    assert "Fig. 7" not in (out / "report.md").read_text()
    assert json.loads((out / "results.json").read_text())["sweep"] is None
    assert (out / "notes.md").read_text() == "mine"


def test_an_archive_name_in_the_fetch_lock_file_that_is_a_path_is_refused(tmp_path):
    from peac.fetch.release import _previous_still_valid

    with pytest.raises(PeacError, match="an archive's file name in the lock file must be a plain file or folder name"):
        _previous_still_valid({"../../x.tar": "0" * 64}, set(), tmp_path, print)


def test_follow_removes_the_leftovers_of_dead_workers_only(tmp_path):
    from peac.follow.runner import _remove_leftovers

    dead, alive = _dead_pid(), os.getpid()
    out, record = tmp_path / "out", tmp_path / "record"
    names = [record / "ROPA" / "scenario1" / f".instance_01.partial-{dead}",
             record / "ROPA" / "scenario1" / f".instance_02.partial-{alive}", record / "ROPA" / "scenario1" / "instance_03"]
    for folder in names:
        folder.mkdir(parents=True)
    _remove_leftovers(out, record)
    assert [p.exists() for p in names] == [False, True, True]


def test_a_staging_folder_in_use_is_never_taken_for_a_dead_runs(tmp_path, monkeypatch):
    target = tmp_path / "report"
    with atomic.staged_folder(target, owned=lambda rel: False) as stage:
        # seen from another PID namespace (a container), the writer's pid does not run
        monkeypatch.setattr(atomic, "pid_alive", lambda pid: False)
        atomic.clean_stale(target)
        assert stage.is_dir()
        monkeypatch.undo()
        (stage / "table1.csv").write_text("new")
    assert (target / "table1.csv").read_text() == "new"
