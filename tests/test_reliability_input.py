"""One bad input, one line, exit 2: hostile archives, tampered run and model files, bad
arguments and configs, a full disk or a file-size limit, special files, slow servers,
a memory limit and control characters in paths."""

from __future__ import annotations

import errno
import io
import json
import os
import shutil
import subprocess
import sys
import threading
import time
import zipfile
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

import peac.cache
import peac.instance_writer
from peac.check import check_dataset
from peac.cli.main import app
from peac.dataset import Camera, DatasetInfo, read_dataset_info, write_dataset_info
from peac.errors import PeacError
from peac.experiment.protocol import load_experiment_config
from peac.experiment.train import train
from peac.fetch import RetryPolicy
from peac.fetch.download import download
from peac.fetch.unpack import unpack_into_place
from peac.index import read_depth
from tests import rosbagfakes
from tests.fakedata import write_fake_dataset
from tests.test_experiment import HASH, small_config, toys, write_cache  # noqa: F401  (toys: a fixture)

REPO = Path(__file__).resolve().parents[1]


def _errors(result) -> list[str]:
    """The error lines of a CLI result, after checking it ended cleanly with exit 2."""
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    return [line for line in result.stderr.splitlines() if line.startswith("error")]


# --- 9: zip members peac cannot unpack ----------------------------------------------------------
def _zip_with(method: int = zipfile.ZIP_STORED, encrypted: bool = False) -> bytes:
    """A stored zip whose member's headers then claim another compression method or encryption
    (both the local header and the central directory, as an archiver writes them)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as zf:
        zf.writestr("data/dataset.toml", 'name = "x"\n')
        zf.writestr("data/scenario1/lux.csv", "frame,lux\n0,1.0\n")
    data = bytearray(buf.getvalue())
    for sig, flag_at, method_at in ((b"PK\x03\x04", 6, 8), (b"PK\x01\x02", 8, 10)):
        pos = data.find(sig)
        while pos >= 0:
            if encrypted:
                data[pos + flag_at] |= 0x1
            data[pos + method_at: pos + method_at + 2] = method.to_bytes(2, "little")
            pos = data.find(sig, pos + 4)
    return bytes(data)


@pytest.mark.parametrize("kind,message", [
    ("encrypted", "member 'data/dataset.toml' is encrypted (password-protected); unpack it yourself and give peac the folder"),
    ("deflate64", "member 'data/dataset.toml' is compressed with Deflate64, which peac cannot unpack (it reads stored, "
                  "Deflate, bzip2, LZMA); repack it as tar.gz or a Deflate zip"),
])
def test_zip_members_peac_cannot_read_are_one_line(tmp_path, kind, message):
    archive = tmp_path / "a.zip"
    archive.write_bytes(_zip_with(9) if kind == "deflate64" else _zip_with(encrypted=True))
    (tmp_path / "dest").mkdir()
    with pytest.raises(PeacError) as err:
        unpack_into_place([archive], tmp_path / "dest" / "data")
    assert str(err.value) == f"{archive}: {message}"
    assert list((tmp_path / "dest").iterdir()) == []


# --- 9: a tampered but well-formed run.json / method.json ---------------------------------------
@pytest.fixture
def trained(tmp_path, toys):  # noqa: F811
    cache_dir = write_cache(tmp_path / "cache")
    run = tmp_path / "run"
    train(cache_dir, run, small_config(), methods=["Toy"], progress=False)
    return run, cache_dir


def _edit_json(path: Path, change) -> None:
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))


RUN_TAMPERINGS = {
    "hash a number": lambda r: r.update(feature_config_hash=7),
    "modalities a string": lambda r: r.update(modalities="HOG"),
    "modality width text": lambda r: r.update(modalities=[["HOG", "color", "3"]]),
    "split missing": lambda r: r.pop("split"),
    "split pairs of three": lambda r: r["split"].update(test=[[1, 2, 3]]),
    "methods a list": lambda r: r.update(methods=["Toy"]),
    "status a string": lambda r: r["methods"].update(Toy="trained"),
    "unknown status": lambda r: r["methods"]["Toy"].update(status="done"),
    "unknown method": lambda r: (r["methods"].update(NoSuch={"status": "trained", "reason": ""}),
                                 r["method_order"].append("NoSuch")),
    "no method": lambda r: r.update(methods={}, method_order=[]),
    "order names another method": lambda r: r.update(method_order=["Other"]),
    "order a dict": lambda r: r.update(method_order={"Toy": 1}),
    "sweep a number": lambda r: r.update(sweep=3),
    "train_frames text": lambda r: r.update(train_frames="30"),
}


@pytest.mark.parametrize("what", list(RUN_TAMPERINGS))
def test_a_tampered_run_json_is_one_line_naming_it(trained, tmp_path, what):
    run, cache_dir = trained
    _edit_json(run / "run.json", RUN_TAMPERINGS[what])
    runner = CliRunner()
    for args in (["eval", "--run", str(run), "--cache", str(cache_dir), "--out", str(tmp_path / "rep")],
                 ["follow", "--run", str(run), "--out", str(tmp_path / "fol")]):
        errors = _errors(runner.invoke(app, args))
        assert len(errors) == 1 and errors[0].startswith(f"error: {run / 'run.json'}: not a run peac wrote: "), errors
    assert not (tmp_path / "rep").exists() and not (tmp_path / "fol").exists()


METHOD_TAMPERINGS = {
    "params a list": lambda m: m.update(params=[1]),
    "unknown parameter": lambda m: m["params"].update(nosuch=1),
    "modalities a number": lambda m: m.update(modalities=3),
    "modality of two": lambda m: m.update(modalities=[["HOG", "color"]]),
    "state a list": lambda m: m.update(state=[]),
    "log a string": lambda m: m.update(training_log="x"),
    "name a list": lambda m: m.update(name=["Toy"]),
    "params missing": lambda m: m.pop("params"),
    "modalities missing": lambda m: m.pop("modalities"),
    "config hash missing": lambda m: m.pop("config_hash"),
    "config hash null": lambda m: m.update(config_hash=None),
}


@pytest.mark.parametrize("what", list(METHOD_TAMPERINGS))
def test_a_tampered_method_json_is_one_line_naming_it(trained, tmp_path, what):
    run, cache_dir = trained
    method_json = run / "models" / "Toy" / "method.json"
    _edit_json(method_json, METHOD_TAMPERINGS[what])
    result = CliRunner().invoke(app, ["eval", "--run", str(run), "--cache", str(cache_dir), "--out", str(tmp_path / "rep")])
    errors = _errors(result)
    assert len(errors) == 1 and errors[0].startswith(f"error: {method_json}: "), errors
    assert not (tmp_path / "rep").exists()


def test_a_run_config_of_another_shape_is_one_line(trained, tmp_path):
    run, cache_dir = trained
    for change in (lambda c: c.update(report=["Toy"]), lambda c: c["report"].update(weights_method=["Toy"]),
                   lambda c: c["methods"].update(Toy=3)):
        shutil.copy(run / "config.json", tmp_path / "config.json")
        _edit_json(run / "config.json", change)
        result = CliRunner().invoke(app, ["eval", "--run", str(run), "--cache", str(cache_dir), "--out", str(tmp_path / "r")])
        errors = _errors(result)
        assert len(errors) == 1 and errors[0].startswith(f"error: {run / 'config.json'}: "), errors
        shutil.copy(tmp_path / "config.json", run / "config.json")


# --- 9: arguments that used to end in a traceback ------------------------------------------------
def test_synth_refuses_a_negative_seed(tmp_path):
    result = CliRunner().invoke(app, ["synth", str(tmp_path / "s"), "--preset", "mini", "--seed", "-1", "--no-progress"])
    assert _errors(result) == ["error: --seed must be 0 or more, not -1"]
    assert not (tmp_path / "s").exists()


@pytest.mark.parametrize("methods", ["", ",", " , "])
def test_train_refuses_an_empty_method_list(tmp_path, toys, methods):  # noqa: F811
    cache_dir = write_cache(tmp_path / "cache")
    result = CliRunner().invoke(app, ["train", "--cache", str(cache_dir), "--out", str(tmp_path / "run"),
                                      "--methods", methods, "--set", "protocol.train_frames=30"])
    errors = _errors(result)
    assert len(errors) == 1 and errors[0].startswith("error: --methods names no method; known: "), errors
    assert not (tmp_path / "run" / "run.json").exists()


# --- 12: protocol values that were silently dropped or accepted ----------------------------------
@pytest.mark.parametrize("text,message", [
    ("[protocol]\ntest_scenarios = [7]\n", "protocol.test_scenarios must hold only 1, 2, 3, not 7"),
    ("[protocol]\ntest_scenarios = [2, 2]\n", "protocol.test_scenarios names a scenario twice"),
    ("[protocol]\ntrain_scenario = 4\ntest_scenarios = [2]\n", "protocol.train_scenario must be one of 1, 2, 3, not 4"),
    ("[metrics]\nbootstrap_samples = 0\n", "metrics.bootstrap_samples must be at least 1"),
])
def test_protocol_values_without_meaning_are_refused_naming_the_file_and_key(tmp_path, text, message):
    cfg = tmp_path / "experiment.toml"
    cfg.write_text(text)
    with pytest.raises(PeacError) as err:
        load_experiment_config(cfg)
    assert str(err.value) == f"{cfg}: {message}"


# --- 11: a full disk or a file-size limit ---------------------------------------------------------
_UNDER_A_SIZE_LIMIT = """
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit then fails with EFBIG
limit = int(sys.argv.pop(1))
resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
sys.argv[0] = "peac"
import peac.cli.main
peac.cli.main.main()
"""
LIMITED = "cannot write it: file too large (over the file-size limit, `ulimit -f`)"


def _under_a_size_limit(limit: int, args, tmp_path: Path, **env):
    env = {**os.environ, "PYTHONPATH": str(REPO), "PYTHONDONTWRITEBYTECODE": "1", **env}
    proc = subprocess.run([sys.executable, "-c", _UNDER_A_SIZE_LIMIT, str(limit), *map(str, args)], capture_output=True,
                          text=True, env=env, cwd=tmp_path, timeout=240)
    assert "Traceback" not in proc.stderr, proc.stderr
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.splitlines()
    return [line for line in lines if line.startswith("error")], lines


@pytest.fixture(scope="module")
def toy_run(tmp_path_factory):
    """A cache and a run of the toy method, trained in a process that registers it as a plug-in."""
    base = tmp_path_factory.mktemp("toyrun")
    cache_dir = write_cache(base / "cache")
    env = {**os.environ, "PYTHONPATH": str(REPO), "PEAC_METHODS": "tests.test_experiment:Toy"}
    subprocess.run([sys.executable, "-m", "peac.cli.main", "train", "--cache", str(cache_dir), "--out", str(base / "run"),
                    "-m", "Toy", "--set", "protocol.train_frames=30", "--set", "report.weights_method='Toy'"],
                   check=True, env=env, capture_output=True, timeout=240)
    return base, cache_dir


@pytest.mark.slow
def test_synth_under_a_file_size_limit_names_the_file(tmp_path):
    errors, _ = _under_a_size_limit(20_000, ["synth", tmp_path / "s", "--preset", "mini", "--no-progress"], tmp_path)
    assert len(errors) == 1 and errors[0].startswith(f"error: {tmp_path / 's'}/") and errors[0].endswith(f".png: {LIMITED}")


@pytest.mark.slow
def test_import_under_a_file_size_limit_names_the_file(tmp_path):
    pytest.importorskip("rosbags")
    bag = tmp_path / "a.bag"
    rosbagfakes.write_recording(bag, kind="ros1", frames=6, lux_hz=4)
    errors, _ = _under_a_size_limit(300, ["import", "bag", bag, "--out", tmp_path / "root", "--scenario", 1,
                                          "--instance", 1, "--no-progress"], tmp_path)
    assert len(errors) == 1 and errors[0].startswith(f"error: {tmp_path / 'root' / 'scenario1'}/"), errors
    assert errors[0].endswith(f".png: {LIMITED}")


@pytest.mark.slow
def test_extract_under_a_file_size_limit_names_the_file(tmp_path):
    root = write_fake_dataset(tmp_path / "data", instances={1: 2, 2: 1}, n_frames=4)
    errors, _ = _under_a_size_limit(3_000, ["extract", root, "--cache", tmp_path / "cache"], tmp_path)
    assert errors and all(e.startswith(f"error: {tmp_path / 'cache'}/") and e.endswith(f".parquet: {LIMITED}") for e in errors)


@pytest.mark.slow
def test_train_under_a_file_size_limit_names_the_file(tmp_path, toy_run):
    base, cache_dir = toy_run
    errors, _ = _under_a_size_limit(100, ["train", "--cache", cache_dir, "--out", tmp_path / "run", "-m", "Toy",
                                          "--set", "protocol.train_frames=30"], tmp_path,
                                    PEAC_METHODS="tests.test_experiment:Toy")
    assert errors == [f"error: {tmp_path / 'run' / 'models' / 'Toy' / 'arrays.npz'}: {LIMITED}"]


@pytest.mark.slow
def test_eval_under_a_file_size_limit_names_the_file(tmp_path, toy_run):
    base, cache_dir = toy_run
    errors, _ = _under_a_size_limit(3_000, ["eval", "--run", base / "run", "--cache", cache_dir, "--out", tmp_path / "rep"],
                                    tmp_path, PEAC_METHODS="tests.test_experiment:Toy")
    assert len(errors) == 1 and errors[0].startswith(f"error: {tmp_path / 'rep'}/") and errors[0].endswith(LIMITED)
    assert not (tmp_path / "rep").exists()


class _FullDisk(io.BytesIO):
    def __init__(self, name: str):
        super().__init__()
        self.name, self.mode = name, "wb"

    def write(self, data):
        raise OSError(errno.ENOSPC, "No space left on device")


def _full_disk_open(real_open):
    def fake(path, mode="r", *a, **k):
        if "w" in mode:
            return _FullDisk(os.fspath(path))
        return real_open(path, mode, *a, **k)
    return fake


def test_synth_on_a_full_disk_names_the_file(tmp_path, monkeypatch):
    monkeypatch.setattr(peac.instance_writer, "open", _full_disk_open(open), raising=False)
    result = CliRunner().invoke(app, ["synth", str(tmp_path / "s"), "--preset", "mini", "--no-progress"])
    errors = _errors(result)
    assert len(errors) == 1 and errors[0].startswith(f"error: {tmp_path / 's'}/scenario1/instance_"), errors
    assert errors[0].endswith(".png: cannot write it: no space left on the device")


def test_import_on_a_full_disk_names_the_file(tmp_path, monkeypatch):
    pytest.importorskip("rosbags")
    bag = tmp_path / "a.bag"
    rosbagfakes.write_recording(bag, kind="ros1", frames=6, lux_hz=4)
    monkeypatch.setattr(peac.instance_writer, "open", _full_disk_open(open), raising=False)
    result = CliRunner().invoke(app, ["import", "bag", str(bag), "--out", str(tmp_path / "root"), "--scenario", "1",
                                      "--instance", "1", "--no-progress"])
    errors = _errors(result)
    assert len(errors) == 1 and errors[0].startswith(f"error: {tmp_path / 'root' / 'scenario1' / 'instance_01'}/color/"), errors
    assert errors[0].endswith(".png: cannot write it: no space left on the device")


# --- 13: special files, quotes, slow servers, memory, control characters -------------------------
def _within(seconds: float, fn, fifo: Path):
    """``fn()`` in a thread; if it is still blocked after ``seconds`` (opening the FIFO), unblock it and fail."""
    out = []
    worker = threading.Thread(target=lambda: out.append(fn()), daemon=True)
    worker.start()
    worker.join(seconds)
    if worker.is_alive():
        os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))  # the blocked reader gets an empty file
        worker.join(seconds)
        pytest.fail(f"blocked on the FIFO {fifo}")
    return out[0]


@pytest.mark.parametrize("full", [False, True])
def test_a_fifo_named_like_a_frame_does_not_hang_check(tmp_path, full):
    root = write_fake_dataset(tmp_path / "data", instances={1: 2, 2: 1, 3: 1}, n_frames=3)
    frame = root / "scenario1" / "instance_01" / "color" / "000001.png"
    frame.unlink()
    os.mkfifo(frame)
    report = _within(30, lambda: check_dataset(root, full=full), frame)
    assert [str(p) for p in report.problems] == [f"{frame}: is a FIFO, not an image file"]


def test_extract_refuses_a_fifo_frame_without_opening_it(tmp_path):
    fifo = tmp_path / "000001.png"
    os.mkfifo(fifo)

    def read():
        with pytest.raises(PeacError) as err:
            read_depth(fifo)
        return err.value

    assert str(_within(30, read, fifo)) == f"{fifo}: is a FIFO, not an image file"


@pytest.mark.parametrize("name", ['say "cheese"', "back\\slash", "new\nline", "tab\there"])
def test_dataset_toml_escapes_the_root_folders_name(tmp_path, name):
    root = tmp_path / name
    info = DatasetInfo(name=name, version='1.0 "b"', source="recorded", fps=30.0, camera=Camera(), extra={"note": name})
    write_dataset_info(root, info)
    back = read_dataset_info(root)
    assert (back.name, back.version, back.extra["note"]) == (name, '1.0 "b"', name)


class _Drip(BaseHTTPRequestHandler):
    """Promises 10 kB and sends one byte every 0.1 s: never silent, never done."""

    protocol_version = "HTTP/1.1"

    def log_message(self, *args):
        pass

    def do_GET(self):
        self.send_response(200)
        self.send_header("Content-Type", "application/octet-stream")
        self.send_header("Content-Length", "10000")
        self.end_headers()
        try:
            for _ in range(10000):
                self.wfile.write(b"x")
                self.wfile.flush()
                time.sleep(0.1)
        except OSError:
            pass


class _QuietServer(ThreadingHTTPServer):
    daemon_threads = True

    def handle_error(self, request, client_address):
        """The client hangs up on the drip: that is the test."""


def test_a_server_that_drips_bytes_times_out(tmp_path, monkeypatch):
    for var in ("HTTP_PROXY", "http_proxy", "ALL_PROXY", "all_proxy"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("NO_PROXY", "127.0.0.1")
    httpd = _QuietServer(("127.0.0.1", 0), _Drip)
    threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True).start()
    url = f"http://127.0.0.1:{httpd.server_address[1]}/a.zip"
    policy = RetryPolicy(retries=1, backoff_s=0.01, max_backoff_s=0.01, timeout_s=5.0, low_speed_bytes_per_s=100,
                         low_speed_s=1.0)
    start = time.monotonic()
    try:
        with pytest.raises(PeacError) as err:
            download([url], tmp_path / "a.zip", policy=policy)
    finally:
        httpd.shutdown()
        httpd.server_close()
    assert time.monotonic() - start < 10  # two tries of about a second each
    assert str(err.value).startswith(f"could not download a.zip: {url}: too slow: ")
    assert str(err.value).endswith("under 100 bytes/s (after 2 tries)")
    assert not (tmp_path / "a.zip").exists()


def test_out_of_memory_reading_a_sound_cache_file_is_not_damage(tmp_path, monkeypatch):
    cache_dir = write_cache(tmp_path / "cache")
    path = cache_dir / "scenario1" / "instance_01.parquet"

    def no_memory(*a, **k):
        raise pa.ArrowMemoryError("malloc of size 1048576 failed")

    monkeypatch.setattr(pq, "read_table", no_memory)
    with pytest.raises(PeacError) as err:
        peac.cache.read_instance_table(path)
    assert str(err.value) == f"out of memory reading {path}; free some or raise the limit (`ulimit -v`) and rerun"
    monkeypatch.setattr(pq, "read_schema", no_memory)
    with pytest.raises(PeacError, match="^out of memory reading "):
        peac.cache.read_meta(path)


@pytest.mark.slow
def test_out_of_memory_under_a_real_address_space_limit_is_one_line(tmp_path):
    """Under `ulimit -v` set just above what the process holds, reading a sound cache file
    that needs more is "out of memory", never "damaged"."""
    cache_dir = write_cache(tmp_path / "cache", instances={1: 1}, layout=[("HOG", "color", 4000)])
    path = cache_dir / "scenario1" / "instance_01.parquet"
    code = f"""
import resource, sys
import peac.cache
from peac.errors import PeacError
def vm():
    with open("/proc/self/status") as fh:
        return next(int(l.split()[1]) * 1024 for l in fh if l.startswith("VmSize:"))
limit = vm() + 4 * 2**20
resource.setrlimit(resource.RLIMIT_AS, (limit, resource.getrlimit(resource.RLIMIT_AS)[1]))
try:
    peac.cache.read_instance_table({str(path)!r})
except PeacError as exc:
    print(exc)
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(REPO)})
    assert "damaged" not in proc.stdout, proc.stdout
    assert proc.stdout.startswith(f"out of memory reading {path}"), (proc.stdout, proc.stderr[-400:])


@pytest.mark.parametrize("name", ["new\nline", "carriage\rreturn", "esc\x1b[31mred", "bell\x07"])
def test_control_characters_in_a_path_stay_in_one_line(tmp_path, name):
    root = tmp_path / name
    result = CliRunner().invoke(app, ["check", str(root)])
    escaped = str(root).encode("unicode_escape").decode()
    errors = _errors(result)
    assert len(result.stderr.splitlines()) == 1 and errors[0].startswith(f"error: {escaped}"), result.stderr
    assert not any(c in result.stderr.rstrip("\n") for c in "\n\r\x1b\x07")


def test_undecodable_bytes_of_a_name_are_escaped(tmp_path):
    root = Path(os.fsdecode(os.fsencode(tmp_path) + b"/caf\xe9"))
    result = CliRunner().invoke(app, ["check", str(root)])
    errors = _errors(result)
    assert errors[0].startswith(f"error: {tmp_path}/caf\\xe9")


# --- links in a run or report folder pointing outside it: nothing is written through them ------------
@pytest.mark.slow
@pytest.mark.parametrize("link", ["report/weights/Toy", "report/figures", "report/weights"])
def test_eval_writes_nothing_through_a_link_out_of_the_report(trained, tmp_path, link):
    run, cache_dir = trained
    runner = CliRunner()
    args = ["eval", "--run", str(run), "--cache", str(cache_dir), "--out", str(tmp_path / "report")]
    assert runner.invoke(app, args).exit_code == 0
    outside = tmp_path / "outside"
    outside.mkdir()
    entry = tmp_path / link
    shutil.rmtree(entry)
    os.symlink(outside, entry)
    errors = _errors(runner.invoke(app, args))
    assert errors == [f"error: {entry}: is a link to a folder outside report ({outside}); nothing is written through it: "
                      "remove it or make it a folder"]
    assert list(outside.iterdir()) == [] and os.readlink(entry) == str(outside)


@pytest.mark.slow
def test_eval_keeps_a_folder_named_like_one_of_its_files(trained, tmp_path):
    run, cache_dir = trained
    runner = CliRunner()
    args = ["eval", "--run", str(run), "--cache", str(cache_dir), "--out", str(tmp_path / "report")]
    assert runner.invoke(app, args).exit_code == 0
    (tmp_path / "report" / "table1.csv").unlink()
    (tmp_path / "report" / "table1.csv").mkdir()
    (tmp_path / "report" / "table1.csv" / "mine.txt").write_text("mine\n")
    errors = _errors(runner.invoke(app, args))
    assert errors == [f"error: {tmp_path / 'report' / 'table1.csv'}: is a folder where a file of this output belongs; "
                      "move it away and rerun"]
    assert (tmp_path / "report" / "table1.csv" / "mine.txt").read_text() == "mine\n"


def test_eval_refuses_a_file_where_its_folder_belongs(trained, tmp_path):
    run, cache_dir = trained
    (tmp_path / "report").mkdir()
    (tmp_path / "report" / "figures").write_text("mine\n")
    errors = _errors(CliRunner().invoke(app, ["eval", "--run", str(run), "--cache", str(cache_dir),
                                              "--out", str(tmp_path / "report")]))
    assert len(errors) == 1 and errors[0].startswith(f"error: {tmp_path / 'report' / 'figures'}/"), errors
    assert errors[0].endswith(": cannot write it: a file stands where one of its folders belongs")
    assert (tmp_path / "report" / "figures").read_text() == "mine\n"


@pytest.mark.parametrize("link", ["models", "models/Toy", "sweep"])
def test_train_writes_nothing_through_a_link_out_of_the_run(trained, tmp_path, link):
    run, cache_dir = trained
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "keep.txt").write_text("outside\n")
    entry = run / link
    if entry.is_dir():
        shutil.rmtree(entry)
    os.symlink(outside, entry)
    result = CliRunner().invoke(app, ["train", "--cache", str(cache_dir), "--out", str(run), "-m", "Toy",
                                      "--set", "protocol.train_frames=30"])
    # the new run is built beside the old one, which carries the link over: refused, never written through
    assert result.exit_code == 2, result.output
    assert _errors(result) == [f"error: {entry}: is a link to a folder outside run ({outside}); nothing is written "
                               "through it: remove it or make it a folder"]
    assert sorted(p.name for p in outside.iterdir()) == ["keep.txt"]
    assert entry.is_symlink() and (run / "run.json").is_file()  # the previous run stays as it was


def test_a_run_json_that_is_a_folder_is_one_line(trained, tmp_path):
    run, cache_dir = trained
    (run / "run.json").unlink()
    (run / "run.json").mkdir()
    errors = _errors(CliRunner().invoke(app, ["eval", "--run", str(run), "--cache", str(cache_dir),
                                              "--out", str(tmp_path / "rep")]))
    assert errors == [f"error: {run / 'run.json'}: is a folder (or lies under a file), not a JSON file"]
