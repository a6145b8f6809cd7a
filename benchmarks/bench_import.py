"""How fast ``peac import bag`` is, and that its memory stays flat however long the bag.

``python -m benchmarks import`` (part of ``make bench``). In a temporary folder
(``PEAC_BENCH_TMP`` chooses where; deleted afterwards) it writes ROS bags of 640 x 480
Xtion-style recordings, raw ``rgb8`` color and ``16UC1`` depth at 30 Hz (about 1.5 MB a
frame), a camera_info and a 10 Hz lux topic, from eight textured frames that compress
like camera frames, then imports each in a child process pinned to one CPU:

- speed: ``PEAC_BENCH_IMPORT_FRAMES`` (300) frames from a ROS 1 bag and from a ROS 2
  MCAP bag; frames per wall-clock second and per CPU second of the importer (on a shared
  machine the wall clock also counts other processes' turns on the CPU);
- memory: a ROS 1 bag of ``PEAC_BENCH_IMPORT_GB`` (3) GiB; the importer's peak resident
  memory against the 300-frame import's, and its resident memory sampled through the run
  (first tenth against last tenth). Skipped, saying so, without the disk space for the bag
  and its PNGs.

The bag was just written, so it is read from the page cache, as a rerun would; the
``peac check`` an import ends with is left out (``benchmarks check`` times it).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import resource
import shutil
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from peac.workers import pin_threads
from peac.importers.bag import import_bag

W, H, FPS = 640, 480, 30.0
T0 = 1_700_000_000 * 1_000_000_000
BYTES_PER_FRAME = W * H * 3 + W * H * 2


def _frames(n: int = 8):
    """Smooth structure plus sensor-like noise, and depth with holes like the Xtion's."""
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    out = []
    for k in range(n):
        base = 100 + 60 * np.sin((xx + 9 * k) / 37) * np.cos(yy / 23)
        rgb = np.clip(base[..., None] + rng.normal(0, 6, (H, W, 3)), 0, 255).astype(np.uint8)
        depth = np.clip(2000 + 800 * np.sin((xx + 5 * k) / 90) + rng.normal(0, 15, (H, W)), 0, 65535).astype(np.uint16)
        depth[:, :40] = 0
        depth[200 + k : 230 + k, 300:360] = 0
        out.append((rgb, depth))
    return out


def write_bag(path: Path, n_frames: int, kind: str = "ros1") -> None:
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC if kind == "ros1" else Stores.ROS2_HUMBLE)
    T, Header, Image = (ts.types[n] for n in ("builtin_interfaces/msg/Time", "std_msgs/msg/Header", "sensor_msgs/msg/Image"))
    Ill = ts.types["sensor_msgs/msg/Illuminance"]
    ser = ts.serialize_ros1 if kind == "ros1" else ts.serialize_cdr

    def header(ns):
        t = T(sec=ns // 10**9, nanosec=ns % 10**9)
        return Header(seq=0, stamp=t, frame_id="camera") if kind == "ros1" else Header(stamp=t, frame_id="camera")

    if kind == "ros1":
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    frames = _frames()
    with writer:
        img = "sensor_msgs/msg/Image"
        color = writer.add_connection("/camera/rgb/image_raw", img, typestore=ts)
        depth = writer.add_connection("/camera/depth_registered/image_raw", img, typestore=ts)
        lux = writer.add_connection("/lux", "sensor_msgs/msg/Illuminance", typestore=ts)
        period = round(1e9 / FPS)
        for k in range(n_frames):
            ns = T0 + k * period
            rgb, d = frames[k % len(frames)]
            writer.write(color, ns + 4_000_000, ser(Image(header=header(ns), height=H, width=W, encoding="rgb8", is_bigendian=0,
                                                          step=W * 3, data=rgb.reshape(-1)), img))
            writer.write(depth, ns + 6_000_000, ser(Image(header=header(ns + 2_000_000), height=H, width=W, encoding="16UC1",
                                                          is_bigendian=0, step=W * 2, data=d.view(np.uint8).reshape(-1)), img))
            if k % 3 == 0:
                writer.write(lux, ns + 1_000_000, ser(Ill(header=header(ns), illuminance=50.0 + k % 500, variance=0.0),
                                                      "sensor_msgs/msg/Illuminance"))


def _rss_kib() -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return 0


def _schedstat() -> tuple[float, float]:
    """This thread's (CPU seconds, seconds spent runnable but waiting for the CPU)."""
    try:
        with open("/proc/thread-self/schedstat") as fh:
            on_cpu, waiting, _ = (int(v) for v in fh.read().split())
        return on_cpu / 1e9, waiting / 1e9
    except (OSError, ValueError):
        return float("nan"), float("nan")


def _child(bag: str, root: str, cpu: int, q) -> None:
    pin_threads(cpu)
    samples, done = [], threading.Event()

    def sample():
        while not done.wait(0.25):
            samples.append(_rss_kib())

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    wall, cpu_t, (_, queued) = time.perf_counter(), time.process_time(), _schedstat()
    r = import_bag([bag], root, 1, 1, check=False)
    wall, cpu_t, queued = time.perf_counter() - wall, time.process_time() - cpu_t, _schedstat()[1] - queued
    done.set()
    sampler.join()
    q.put({"frames": r.frames, "wall": wall, "cpu": cpu_t, "queued": queued, "maxrss_kib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
           "samples": samples})


def _import(bag: Path, root: Path) -> dict:
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    cpu = sorted(os.sched_getaffinity(0))[-1]
    p = ctx.Process(target=_child, args=(str(bag), str(root), cpu, q))
    p.start()
    out = q.get()
    p.join()
    return out


def _speed(label: str, r: dict) -> None:
    print(f"{label}: {r['frames']} frames in {r['wall']:.1f} s wall ({r['frames'] / r['wall']:.1f} frames/s), "
          f"{r['cpu']:.1f} CPU s ({r['frames'] / r['cpu']:.1f} frames per CPU second), peak RSS {r['maxrss_kib'] / 1024:.0f} MiB; "
          f"of the wall time {r['queued']:.1f} s waiting for the CPU behind other processes, "
          f"{max(0.0, r['wall'] - r['cpu'] - r['queued']):.1f} s waiting for the disk")


def run() -> None:
    n = int(os.environ.get("PEAC_BENCH_IMPORT_FRAMES", 300))
    gib = float(os.environ.get("PEAC_BENCH_IMPORT_GB", 3.0))
    tmp = Path(tempfile.mkdtemp(prefix="peac-bench-import-", dir=os.environ.get("PEAC_BENCH_TMP")))
    try:
        results = {}
        for kind, name in (("ros1", "speed.bag"), ("mcap", "speed_mcap")):
            bag = tmp / name
            start = time.perf_counter()
            write_bag(bag, n, kind)
            size = sum(f.stat().st_size for f in bag.rglob("*") if f.is_file()) if bag.is_dir() else bag.stat().st_size
            print(f"wrote a {kind} bag of {n} frames 640x480 rgb8 + 16UC1 ({size / 2**20:.0f} MiB) in {time.perf_counter() - start:.1f} s")
            results[kind] = _import(bag, tmp / f"root-{kind}")
            _speed(f"import {kind}, one CPU", results[kind])
            shutil.rmtree(tmp / f"root-{kind}")
            shutil.rmtree(bag) if bag.is_dir() else bag.unlink()

        big_frames = int(gib * 2**30 / BYTES_PER_FRAME)
        need = big_frames * BYTES_PER_FRAME * 1.8  # the bag and the PNGs beside it
        free = shutil.disk_usage(tmp).free
        if free < need:
            print(f"memory: skipped, {free / 2**30:.1f} GiB free where {need / 2**30:.1f} GiB are needed (set PEAC_BENCH_TMP)")
            return
        bag = tmp / "big.bag"
        start = time.perf_counter()
        write_bag(bag, big_frames)
        print(f"wrote a ros1 bag of {big_frames} frames ({bag.stat().st_size / 2**30:.2f} GiB) in {time.perf_counter() - start:.1f} s")
        big = _import(bag, tmp / "root-big")
        _speed("import of the large bag, one CPU", big)
        s = big["samples"]
        tenth = max(1, len(s) // 10)
        print(f"resident memory: peak {big['maxrss_kib'] / 1024:.0f} MiB for {big['frames']} frames against "
              f"{results['ros1']['maxrss_kib'] / 1024:.0f} MiB for {results['ros1']['frames']}; sampled through the run "
              f"{np.mean(s[:tenth]) / 1024:.0f} MiB (first tenth), {np.mean(s[-tenth:]) / 1024:.0f} MiB (last tenth)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print("(on a shared machine the wall clock counts other processes' turns on the CPU and the disk: "
          "frames per CPU second is what one free core would give)")
