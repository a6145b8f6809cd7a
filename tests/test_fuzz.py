"""Random damage of a mini dataset, seeded: `peac check` and `peac extract` exit 0 or 2 and never
print a traceback, and extract never changes the cache file of an instance that was not damaged.
Part two damages run and report folders for `peac eval`, `peac follow` and `peac train`.

Most damages go through `peac check` (quick or full); every tenth also through `peac
extract` against a cache extracted before the damage.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

import peac.extract
from peac.cli.main import app
from tests.fakedata import write_fake_dataset
from tests.test_experiment import toys  # noqa: F401  (a fixture)
from tests.test_extract import TinyExtractor, file_bytes, run, write_config

CASES = 300
EXTRACT_EVERY = 10
INSTANCES = ["scenario1/instance_01", "scenario1/instance_02", "scenario2/instance_01"]
TOKENS = ["", "nan", "inf", "-inf", "-1", "1.7", "1e400", "abc", "0", "99999", " ", '"', "1,2", "0x10", "\x00", "é", "-0", "3e-5"]


# --- damages: each takes (rng, root, instance folder) and returns what it did ---------------------------------
def _files(inst: Path) -> list[Path]:
    return sorted(p for p in inst.rglob("*") if p.is_file())


def _pick(rng, items):
    return items[int(rng.integers(len(items)))]


def truncate(rng, root, inst):
    f = _pick(rng, _files(inst))
    data = f.read_bytes()
    n = int(rng.integers(0, max(1, len(data))))
    f.write_bytes(data[:n])
    return f"truncate {f.relative_to(root)} to {n} bytes"


def flip(rng, root, inst):
    f = _pick(rng, _files(inst))
    data = bytearray(f.read_bytes())
    if not data:
        return "flip in an empty file"
    for _ in range(int(rng.integers(1, 4))):
        data[int(rng.integers(len(data)))] ^= int(rng.integers(1, 256))
    f.write_bytes(bytes(data))
    return f"flip bytes of {f.relative_to(root)}"


def replace(rng, root, inst):
    f = _pick(rng, _files(inst))
    content = _pick(rng, [b"", b"hello", bytes(rng.integers(0, 256, int(rng.integers(1, 400)), dtype=np.uint8)),
                          b"\x89PNG\r\n\x1a\n", b"frame,x\n"])
    f.write_bytes(content)
    return f"replace {f.relative_to(root)} with {len(content)} bytes"


def delete(rng, root, inst):
    target = _pick(rng, _files(inst) + [inst / "color", inst / "depth", inst])
    shutil.rmtree(target) if target.is_dir() else target.unlink()
    return f"delete {target.relative_to(root)}"


def png_size(rng, root, inst):
    f = _pick(rng, sorted(inst.glob("*/*.png")))
    data = bytearray(f.read_bytes())
    w, h = (_pick(rng, [0, 1, 63, 64, 65, 48, 60000, 2**31 - 1, 2**32 - 1]) for _ in range(2))
    data[16:24] = struct.pack(">II", w, h)
    data[29:33] = struct.pack(">I", zlib.crc32(bytes(data[12:29])))
    f.write_bytes(bytes(data))
    return f"header of {f.relative_to(root)} claims {w}x{h}"


def other_image(rng, root, inst):
    f = _pick(rng, sorted(inst.glob("*/*.png")))
    kind = _pick(rng, ["jpeg", "8-bit", "16-bit rgb", "small", "large", "swap"])
    if kind == "jpeg":
        f.write_bytes(bytes(cv2.imencode(".jpg", np.zeros((48, 64, 3), np.uint8))[1]))
    elif kind == "swap":
        other = f.parent.parent / ("depth" if f.parent.name == "color" else "color") / f.name
        if other.is_file():
            a, b = f.read_bytes(), other.read_bytes()
            f.write_bytes(b)
            other.write_bytes(a)
    else:
        img = {"8-bit": np.ones((48, 64), np.uint8), "16-bit rgb": np.ones((48, 64, 3), np.uint16),
               "small": np.ones((24, 32), np.uint16), "large": np.ones((96, 128, 3), np.uint8)}[kind]
        cv2.imwrite(str(f), img)
    return f"{kind} image as {f.relative_to(root)}"


def csv_cell(rng, root, inst):
    f = inst / _pick(rng, ["lux.csv", "boxes.csv"])
    if not f.is_file():
        return "no csv"
    lines = f.read_text().splitlines()
    if len(lines) < 2:
        return "short csv"
    row = int(rng.integers(len(lines)))
    cells = lines[row].split(",")
    col = int(rng.integers(len(cells)))
    cells[col] = _pick(rng, TOKENS)
    lines[row] = ",".join(cells)
    f.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return f"{f.relative_to(root)} line {row + 1} column {col + 1} = {cells[col]!r}"


def csv_rows(rng, root, inst):
    f = inst / _pick(rng, ["lux.csv", "boxes.csv"])
    if not f.is_file():
        return "no csv"
    lines = f.read_text().splitlines()
    kind = _pick(rng, ["header only", "drop", "duplicate", "shuffle", "extra column", "no header", "blank lines"])
    body = lines[1:]
    if kind == "header only":
        body = []
    elif kind == "drop" and body:
        body.pop(int(rng.integers(len(body))))
    elif kind == "duplicate" and body:
        body.append(_pick(rng, body))
    elif kind == "shuffle":
        body = [body[k] for k in rng.permutation(len(body))]
    elif kind == "extra column":
        lines[0] += ",extra"
        body = [b + ",1" for b in body]
    elif kind == "no header":
        lines = [""]
    elif kind == "blank lines":
        body = [x for b in body for x in (b, "")]
    f.write_text("\n".join(lines[:1] + body) + "\n")
    return f"{kind}: {f.relative_to(root)}"


def stray_frame(rng, root, inst):
    which = _pick(rng, ["color", "depth"])
    frame = _pick(rng, [3, 7, 999999])
    (inst / which).mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(inst / which / f"{frame:06d}.png"), np.ones((48, 64), np.uint16))
    return f"stray {which} frame {frame}"


DAMAGES = [truncate, flip, replace, delete, png_size, other_image, csv_cell, csv_cell, csv_rows, stray_frame]


def dataset_toml(rng, root):
    f = root / "dataset.toml"
    text = f.read_text()
    kind = _pick(rng, ["truncate", "garbage", "width", "delete"])
    if kind == "truncate":
        f.write_text(text[: int(rng.integers(len(text)))])
    elif kind == "garbage":
        f.write_bytes(bytes(rng.integers(0, 256, 64, dtype=np.uint8)))
    elif kind == "width":
        value = _pick(rng, ["0", "-1", "32", "nan", "1e9", '"x"'])
        f.write_text(text.replace("width = 64", f"width = {value}"))
    else:
        f.unlink()
    return f"dataset.toml: {kind}"


# --- the test ------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    base = tmp_path_factory.mktemp("fuzz")
    root = write_fake_dataset(base / "data", instances={1: 2, 2: 1}, n_frames=3, size=(64, 48))
    cfg = write_config(base / "features.toml", variant=0)
    summary = run(root, base / "cache", cfg)
    assert [r.status for r in summary.instances] == ["written"] * 3
    return root, base / "cache", summary.cache_dir.name, cfg


def _no_traceback(result, what: str) -> None:
    assert result.exception is None or isinstance(result.exception, SystemExit), f"{what}: {result.exception!r}"
    assert result.exit_code in (0, 2), f"{what}: exit {result.exit_code}\n{result.output}"
    assert "Traceback" not in result.output, what
    errors = [line for line in result.output.splitlines() if line.startswith("error:")]
    assert all("\n" not in e for e in errors)


@pytest.mark.slow
def test_random_damage_is_refused_cleanly_and_spares_the_other_instances(pristine, tmp_path, monkeypatch):
    monkeypatch.setattr(peac.extract, "_default_factory", TinyExtractor)
    root0, cache0, chash, cfg = pristine
    reference = file_bytes(cache0 / chash)
    runner = CliRunner()
    rng = np.random.default_rng(20261216)
    extracted = 0
    root = tmp_path / "data"
    shutil.copytree(root0, root)  # copy2: times kept, so the cache's fingerprints still match
    for case in range(CASES):
        if rng.random() < 0.05:
            what, damaged = dataset_toml(rng, root), set(INSTANCES)
        else:
            inst = _pick(rng, INSTANCES)
            what, damaged = _pick(rng, DAMAGES)(rng, root, root / inst), {inst}
        what = f"case {case}: {what}"
        args = ["check", str(root)] + (["--full"] if case % 3 == 0 else [])
        _no_traceback(runner.invoke(app, args), what)
        if case % EXTRACT_EVERY == 0:
            extracted += 1
            cache = tmp_path / f"cache{case}"
            shutil.copytree(cache0, cache)
            result = runner.invoke(app, ["extract", str(root), "--cache", str(cache), "--features", str(cfg)])
            _no_traceback(result, what)
            after = file_bytes(cache / chash) if (cache / chash).is_dir() else {}
            for inst in INSTANCES:
                name = f"{inst}.parquet"
                if inst not in damaged:
                    assert after.get(name) == reference[name], f"{what}: {name} changed"
        # undo the damage: only what it touched is copied back
        shutil.copy2(root0 / "dataset.toml", root / "dataset.toml")
        for inst in damaged:
            shutil.rmtree(root / inst, ignore_errors=True)
            shutil.copytree(root0 / inst, root / inst)
    assert extracted == CASES // EXTRACT_EVERY


# --- part two: damaged run and report folders -----------------------------------------------------------------
# `peac eval`, `peac follow` and `peac train` on a run folder and a report folder damaged at random (JSON fields,
# names, extra files, folders and files swapped, links pointing outside): each exits 0 or 2 without a traceback,
# touches nothing outside the folders it was given, and loses no file of the user's.
RUN_CASES = 24
TRAIN_EVERY = 4
VALUES = [None, 0, -1, 1.5, 1e308, True, "", "x", "../x", "a/b", "Toy", [], [1, 2], [[1, 2]], {}, {"status": "trained"},
          "\n", "é" * 300]
NAMES = ["../evil", "", "a/b", "x" * 250, ".", "..", "Toy\n", "NoSuch", "HOG"]
NOTES = "NOTES.md"  # a user's file in the run and in the report folder: never lost


def _snapshot(folder: Path) -> dict[str, object]:
    """Every entry under ``folder``: a link's target, a file's bytes, a folder's presence (links not followed)."""
    out: dict[str, object] = {}
    for path in sorted(folder.rglob("*")):
        key = path.relative_to(folder).as_posix()
        if path.is_symlink():
            out[key] = ("link", os.readlink(path))
        elif path.is_file():
            out[key] = ("file", path.read_bytes())
        else:
            out[key] = ("folder",)
    return out


def _json_files(work: Path) -> list[Path]:
    return sorted(p for p in (work / "run").rglob("*.json") if p.is_file() and not p.is_symlink()) + \
        sorted(p for p in (work / "report").glob("*.json") if p.is_file() and not p.is_symlink())


def _entries(work: Path, which: str) -> list[Path]:
    return sorted(p for p in (work / which).rglob("*") if p.name != NOTES)


def json_field(rng, work):
    f = _pick(rng, _json_files(work))
    data = json.loads(f.read_text())
    node, path = data, []
    while isinstance(node, (dict, list)) and node and rng.random() < 0.7:
        key = _pick(rng, sorted(node)) if isinstance(node, dict) else int(rng.integers(len(node)))
        if not isinstance(node[key], (dict, list)) or not node[key]:
            break
        node, path = node[key], path + [key]
    if isinstance(node, dict) and node:
        key = _pick(rng, sorted(node))
        if rng.random() < 0.2:
            del node[key]
            what = "deleted"
        else:
            node[key] = _pick(rng, VALUES)
            what = f"= {node[key]!r:.30}"
        path.append(key)
    elif isinstance(node, list) and node:
        node[int(rng.integers(len(node)))] = _pick(rng, VALUES)
        what = "item replaced"
    else:
        data = _pick(rng, VALUES)
        what = f"whole file = {data!r:.30}"
    f.write_text(json.dumps(data))
    return f"{f.relative_to(work)} {'/'.join(map(str, path))} {what}"


def method_name(rng, work):
    run = work / "run" / "run.json"
    data = json.loads(run.read_text())
    new = _pick(rng, NAMES)
    data["methods"] = {new: data["methods"].pop("Toy")}
    data["method_order"] = [new]
    run.write_text(json.dumps(data))
    moved = ""
    if rng.random() < 0.5 and new not in ("", ".", "..") and "/" not in new:
        os.rename(work / "run" / "models" / "Toy", work / "run" / "models" / new)
        moved = ", its folder too"
    return f"method renamed {new!r:.30}{moved}"


def extra_file(rng, work):
    folder = _pick(rng, [p for p in _entries(work, "run") + _entries(work, "report") if p.is_dir() and not p.is_symlink()]
                   + [work / "run", work / "report"])
    name = _pick(rng, ["junk.bin", ".run.json.tmp", "run.json.new", "x\ny.csv", ".report.new-1", "method.json", "Toy",
                       "arrays.npz", "weights"])
    target = folder / name
    if target.exists() or target.is_symlink():
        return "extra file: name taken"
    target.write_bytes(bytes(rng.integers(0, 256, int(rng.integers(0, 64)), dtype=np.uint8)))
    return f"extra file {target.relative_to(work)}"


def link_outside(rng, work):
    entry = _pick(rng, _entries(work, "run") + _entries(work, "report"))
    outside = work / "outside"
    target = _pick(rng, [outside / "dir", outside / "file.txt", outside / "model", outside / "missing", Path("/")])
    if entry.is_dir() and not entry.is_symlink():
        shutil.rmtree(entry)
    else:
        entry.unlink()
    os.symlink(target, entry)
    return f"{entry.relative_to(work)} -> {target}"


def swap_kind(rng, work):
    entry = _pick(rng, _entries(work, "run") + _entries(work, "report"))
    if entry.is_dir() and not entry.is_symlink():
        shutil.rmtree(entry)
        entry.write_text("was a folder\n")
        return f"folder {entry.relative_to(work)} is a file"
    entry.unlink()
    entry.mkdir()
    (entry / "inner.txt").write_text("x")
    return f"file {entry.relative_to(work)} is a folder"


def remove(rng, work):
    entry = _pick(rng, _entries(work, "run") + _entries(work, "report"))
    shutil.rmtree(entry) if entry.is_dir() and not entry.is_symlink() else entry.unlink()
    return f"delete {entry.relative_to(work)}"


RUN_DAMAGES = [json_field, json_field, json_field, method_name, extra_file, link_outside, link_outside, swap_kind, remove]


@pytest.fixture(scope="module")
def pristine_run(tmp_path_factory):
    from peac.baselines import registry
    from peac.experiment.evaluation import evaluate
    from peac.experiment.train import train
    from tests.test_experiment import Toy, small_config, write_cache

    with pytest.MonkeyPatch.context() as mp:
        registry.load_methods()
        mp.setitem(registry.METHODS, "Toy", Toy)
        base = tmp_path_factory.mktemp("fuzzrun")
        cache_dir = write_cache(base / "cache")
        train(cache_dir, base / "run", small_config(), methods=["Toy"], progress=False)
        evaluate(base / "run", cache_dir, base / "report", progress=False)
    shutil.copytree(base / "run" / "models" / "Toy", base / "outside" / "model")
    (base / "outside" / "dir").mkdir()
    (base / "outside" / "dir" / "keep.txt").write_text("outside\n")
    (base / "outside" / "file.txt").write_text("outside\n")
    for folder in ("run", "report"):
        (base / folder / NOTES).write_text(f"my notes on this {folder}\n")
    return base, cache_dir


@pytest.mark.slow
def test_damaged_run_and_report_folders_are_refused_cleanly_and_touch_nothing_else(pristine_run, tmp_path, toys):  # noqa: F811
    base, cache_dir = pristine_run
    runner = CliRunner()
    rng = np.random.default_rng(20261222)
    work = tmp_path / "work"
    sentinel = tmp_path / "sentinel"  # the user's other folders, beside the named ones
    sentinel.mkdir()
    (sentinel / "data.csv").write_text("a,b\n1,2\n")
    os.symlink("../work/report", sentinel / "latest")
    before = _snapshot(sentinel)
    cache_before = _snapshot(cache_dir)
    trained = 0
    for case in range(RUN_CASES):
        for name in ("run", "report", "outside"):
            shutil.rmtree(work / name, ignore_errors=True)
            shutil.copytree(base / name, work / name, symlinks=True)
        shutil.rmtree(work / "follow", ignore_errors=True)
        whats = [_pick(rng, RUN_DAMAGES)(rng, work) for _ in range(int(rng.integers(1, 3)))]
        what = f"case {case}: {'; '.join(whats)}"
        outside = _snapshot(work / "outside")
        commands = [["eval", "--run", str(work / "run"), "--cache", str(cache_dir), "--out", str(work / "report")],
                    ["follow", "--run", str(work / "run"), "--out", str(work / "follow"), "--methods", "Toy"]]
        if case % TRAIN_EVERY == 0:
            trained += 1
            commands.append(["train", "--cache", str(cache_dir), "--out", str(work / "run"), "-m", "Toy",
                             "--set", "protocol.train_frames=30", "--set", "report.weights_method='Toy'"])
        for args in commands:
            _no_traceback(runner.invoke(app, args), f"{what}: peac {args[0]}")
            assert _snapshot(work / "outside") == outside, f"{what}: peac {args[0]} touched a folder outside"
            assert _snapshot(sentinel) == before, f"{what}: peac {args[0]} touched the sentinel folder"
            assert _snapshot(cache_dir) == cache_before, f"{what}: peac {args[0]} changed the cache"
            for folder in ("run", "report"):
                notes = work / folder / NOTES
                if (work / folder).is_dir():
                    assert notes.read_text() == f"my notes on this {folder}\n", f"{what}: peac {args[0]} lost {notes}"
    assert trained == RUN_CASES // TRAIN_EVERY
