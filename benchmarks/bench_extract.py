"""Extraction speed and memory: ``python -m benchmarks extract`` (part of ``make bench``).

Frames: ``PEAC_BENCH_BASE_FRAMES`` (12) distinct 640 x 480 frames rendered by the synthetic
generator (two instances, scenarios II and III), copied cyclically into instances of
``PEAC_BENCH_FRAMES`` (300) frames, so PNG decoding, proposals and descriptors see real
synthetic content while the set-up stays short. Figures, each measured in a fresh process:

- per stage on one core (every thread pinned to one CPU, one BLAS thread, process CPU
  time): PNG decode (with the structure and camera-size checks the extractor makes),
  proposals, the shared per-frame work of the descriptors, each of the six descriptors,
  the labels and context columns, parquet write;
- the whole pipeline (``peac.extract.extract``: read, propose, describe, label, write) on
  four instances, on one core and with ``jobs=2``; the targets: one core at 1.35x main's
  speed of 9656950 on the same machine (45 frames/s where that was 33.5) and ``jobs=2`` at
  >= 1.8x one job; the two
  alternating ``PEAC_BENCH_REPEATS`` (3) times, the best run of each reported; the clock
  starts after the modules are imported, as in a long extraction (worker processes import
  theirs inside it). Its CPU time per frame beside the stage sum shows what the driver adds
  (planning, validation, fingerprints, checks of the descriptor output);
- the naive per-crop pipeline (``tests/reference_descriptors.py``) through the same driver
  on one core, on a few frames, and the ratio to the fast one;
- peak resident memory of a one-core run on a dataset 1x and 4x the frames per instance,
  both with the fast PNG decoder loaded (numba adds about 100 MB to a process that loads it):
  flat memory means the two peaks differ by a bounded buffer, not by the data.

The machine may be shared: treat the figures as noisy.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SIZE = (640, 480)
#: one-core frames/s of main at 9656950 on the machine of the last quiet measurement, and the targets
BASELINE_FPS, TARGET_GAIN, TARGET_JOBS2 = 33.5, 1.35, 1.8


# --- data ------------------------------------------------------------------------------------
def _base_frames(folder: Path, n: int) -> Path:
    """Render ``n`` distinct 640x480 frames with the synthetic generator (half per scenario)."""
    from peac.dataset import DatasetInfo, write_dataset_info
    from peac.synth.camera import intrinsics
    from peac.synth.presets import Preset
    from peac.synth.writer import Job, render_instance

    half = max(1, n // 2)
    preset = Preset("bench", SIZE[0], SIZE[1], 15.0, {2: 1, 3: 1}, (half, half))
    for scenario in (2, 3):
        render_instance(folder, preset, 0, Job(scenario, 1, half))
    write_dataset_info(folder, DatasetInfo(name="bench", source="synthetic", fps=15.0, camera=intrinsics(*SIZE)))
    return folder


def _build_root(base: Path, root: Path, instances: int, frames: int) -> Path:
    """``instances`` instances of ``frames`` frames, cycling through the base frames (hard links)."""
    import pandas as pd

    from peac.layout import Layout

    layout = Layout()
    sources = [layout.instance_dir(base, s, 1) for s in (2, 3)]
    root.mkdir(parents=True)
    shutil.copy(base / "dataset.toml", root / "dataset.toml")
    for k in range(instances):
        src = sources[k % len(sources)]
        lux = pd.read_csv(src / layout.lux_file)
        boxes = pd.read_csv(src / layout.boxes_file).set_index("frame")
        dst = layout.instance_dir(root, 1, k + 1)
        (dst / "color").mkdir(parents=True)
        (dst / "depth").mkdir(parents=True)
        lux_rows, box_rows = ["frame,timestamp_s,lux"], ["frame,x,y,w,h"]
        for f in range(frames):
            g = f % len(lux)
            for which in ("color", "depth"):
                pattern = layout.color_path if which == "color" else layout.depth_path
                os.link(pattern(src, g), pattern(dst, f))
            lux_rows.append(f"{f},{f / 15:.6f},{lux.lux.iloc[g]}")
            if g in boxes.index:
                b = boxes.loc[g]
                box_rows.append(f"{f},{b.x},{b.y},{b.w},{b.h}")
        (dst / layout.lux_file).write_text("\n".join(lux_rows) + "\n")
        (dst / layout.boxes_file).write_text("\n".join(box_rows) + "\n")
    return root


# --- children: each figure in a fresh process ----------------------------------------------------
class ReferenceExtractor:
    """The naive pipeline: the per-crop reference descriptors behind the extractor contract."""

    def __init__(self, descriptors: dict):
        from peac.features import FeatureExtractor

        fast = FeatureExtractor(descriptors)
        self.config, self.modalities, self.version = fast.config, fast.modalities, f"reference-{fast.version}"

    def compute(self, color, depth, boxes, camera):
        sys.path.insert(0, str(REPO))
        from tests.reference_descriptors import reference_features

        return {k: v.astype("float32") for k, v in reference_features(color, depth, boxes, camera, self.config).items()}


def _pin_one_core() -> None:
    """Every thread of this process on one CPU, one BLAS and one OpenCV thread."""
    from peac.workers import one_thread

    one_thread(sorted(os.sched_getaffinity(0))[0])


def _child_stages(root: str) -> dict:
    """Per-stage time per frame, on one core."""
    from peac.cache import FeatureFileWriter, load_feature_config
    from peac.context import proposal_context
    from peac.dataset import read_dataset_info
    from peac.extract import InstanceJob, frame_rows
    from peac.features import FeatureExtractor
    from peac.features.extractor import normalize_rows
    from peac.index import build_index, read_color, read_depth
    from peac.png_decode import decoder, warm_up
    from peac.proposals import ProposalGenerator

    _pin_one_core()
    cam = read_dataset_info(root).camera
    cfg = load_feature_config()
    fx = FeatureExtractor(cfg["descriptors"])
    index = build_index(root)
    index = index[index.instance == 1]
    gen = ProposalGenerator(cfg["proposals"], cam)
    t = {k: 0.0 for k in ["decode color", "decode depth", "proposals", "prepare", *[m for m, _, _ in fx.modalities], "context", "write"]}
    job = InstanceJob(1, 1, "", index, cam, cfg, {})
    clock = time.process_time  # CPU time of this process: the machine may be shared
    # the decoder's one-time cost (numba's import and the kernel's load), apart from the per-frame figures
    start = clock()
    warm_up()
    first_read = clock() - start
    tmp = Path(tempfile.mkdtemp()) / "bench.parquet"
    writer = FeatureFileWriter(tmp, fx.modalities, {"bench": True})
    for row in index.itertuples(index=False):
        t0 = clock()
        color = read_color(row.color_path, cam)
        tc = clock()
        depth = read_depth(row.depth_path, cam)
        t1 = clock()
        boxes = gen(color, depth)
        t2 = clock()
        frame = fx.prepare(color, depth, cam)
        t["decode color"] += tc - t0
        t["decode depth"] += t1 - tc
        t["proposals"] += t2 - t1
        t["prepare"] += clock() - t2
        feats = {}
        for name, _, _ in fx.modalities:
            s = clock()
            feats[name] = normalize_rows(fx.modality(name, frame, boxes))
            t[name] += clock() - s
        s = clock()
        keys = frame_rows(job, row, boxes, 0.5)  # labels
        keys |= proposal_context(color, depth, boxes)
        t["context"] += clock() - s
        s = clock()
        writer.write(keys, feats)
        t["write"] += clock() - s
    s = clock()
    writer.close()
    t["write"] += clock() - s
    shutil.rmtree(tmp.parent, ignore_errors=True)
    n = len(index)
    return {"frames": n, "ms_per_frame": {k: 1000 * v / n for k, v in t.items()}, "boxes": int(len(boxes)),
            "widths": {m: w for m, _, w in fx.modalities}, "decoder": decoder(), "first_read_s": first_read}


def _child_extract(root: str, cache: str, jobs: int, one_core: bool, reference: bool, warm: bool = False) -> dict:
    import resource

    from peac import png_decode
    from peac.extract import extract_dataset

    import peac.features  # noqa: F401  (imported on first use: a one-time cost, not a per-frame one)

    if one_core:
        _pin_one_core()
    if warm:  # the decoder loaded whatever the instances' length, so that two peaks compare like with like
        png_decode.warm_up()
    factory = ReferenceExtractor if reference else None
    cpu0 = _cpu_seconds()
    summary = extract_dataset(root, cache, jobs=jobs, progress=False, extractor_factory=factory)
    cpu = _cpu_seconds() - cpu0
    failed = [r.reason for r in summary.failed]
    if failed:
        raise SystemExit(f"extraction failed: {failed[0]}")
    rss_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    children_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return {"frames": summary.frames_written(), "seconds": summary.seconds, "cpu_seconds": cpu,
            "peak_rss_mib": max(rss_kib, children_kib) / 1024}


def _cpu_seconds() -> float:
    import resource

    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _spawn(*args) -> dict:
    out = subprocess.run([sys.executable, "-m", "benchmarks.bench_extract", *map(str, args)], cwd=REPO,
                         capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"benchmark child {args[0]} failed: {out.stderr.strip().splitlines()[-1:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


# --- the report ------------------------------------------------------------------------------------
def run() -> None:
    base_n = int(os.environ.get("PEAC_BENCH_BASE_FRAMES", 12))
    frames = int(os.environ.get("PEAC_BENCH_FRAMES", 300))
    naive_frames = int(os.environ.get("PEAC_BENCH_NAIVE_FRAMES", 6))
    repeats = int(os.environ.get("PEAC_BENCH_REPEATS", 3))
    work = Path(tempfile.mkdtemp(prefix="peac-bench-extract-"))
    try:
        t0 = time.perf_counter()
        base = _base_frames(work / "base", base_n)
        print(f"rendered {base_n} distinct 640x480 frames in {time.perf_counter() - t0:.1f} s", flush=True)
        speed = _build_root(base, work / "speed", 4, frames)  # four instances: two per worker
        naive = _build_root(base, work / "naive", 1, naive_frames)
        small = _build_root(base, work / "mem1", 2, frames // 4)
        large = _build_root(base, work / "mem4", 2, frames)

        stages = _spawn("stages", speed)
        ms = stages["ms_per_frame"]
        total_ms = sum(ms.values())
        print(f"\none core (CPU time), {stages['boxes']} proposals per 640x480 frame, {stages['frames']} frames; widths {stages['widths']}")
        print(f"PNG decoder: {stages['decoder']} (once per process, after its first 200 frames: {stages['first_read_s']:.2f} s CPU to load the kernel); "
              "GIST and GIST-D timed apart here (extraction batches them together)")
        print(f"{'stage':<12}{'ms/frame':>10}{'frames/s':>12}")
        for name, value in ms.items():
            print(f"{name:<12}{value:>10.2f}{1000 / value if value > 0 else float('inf'):>12.1f}")
        print(f"{'sum':<12}{total_ms:>10.2f}{1000 / total_ms:>12.1f}")

        # one core and jobs=2 alternate, each run in a fresh process and a fresh cache; the
        # best of the repeats is the figure (the machine's speed drifts by several per cent)
        ones, twos = [], []
        for r in range(repeats):
            ones.append(_spawn("extract", speed, work / f"c1-{r}", 1, 1, 0))
            twos.append(_spawn("extract", speed, work / f"c2-{r}", 2, 0, 0))
        one, two = (min(runs, key=lambda x: x["seconds"]) for runs in (ones, twos))
        ref = _spawn("extract", naive, work / "c3", 1, 1, 1)
        fps1, fps2, fps_ref = (r["frames"] / r["seconds"] for r in (one, two, ref))
        cpu1, cpu2, cpu_ref = (r["frames"] / r["cpu_seconds"] for r in (one, two, ref))
        target = TARGET_GAIN * BASELINE_FPS
        runs1, runs2 = (", ".join(f"{x['frames'] / x['seconds']:.1f}" for x in runs) for runs in (ones, twos))
        print("\nwhole pipeline (peac.extract: planning and validation, PNG decode, proposals, six descriptors, labels, context columns, parquet write)")
        print(f"  {one['frames']} frames in four instances; best of {repeats} runs each (frames/s of every run: "
              f"one core {runs1}; jobs=2 {runs2})")
        print(f"  one core:        {fps1:7.1f} frames/s wall, {cpu1:.1f} per CPU second   "
              f"(target >= {target:.0f}: {TARGET_GAIN}x main's {BASELINE_FPS} on the machine that measured it)")
        print(f"  jobs=2:          {fps2:7.1f} frames/s   ({fps2 / fps1:.2f}x one core; target >= {TARGET_JOBS2}x); "
              f"{cpu2:.1f} frames per CPU second of the parent and both workers")
        print(f"  naive per-crop:  {fps_ref:7.2f} frames/s wall, {cpu_ref:.2f} per CPU second   "
              f"(fast pipeline is {fps1 / fps_ref:.0f}x faster wall, {cpu1 / cpu_ref:.0f}x per CPU second)")
        print(f"  one core, CPU per frame: {1000 / cpu1:.2f} ms whole pipeline vs {total_ms:.2f} ms stage sum "
              f"({1000 / cpu1 - total_ms:+.2f} ms: planning, validation, fingerprints, output checks)")

        m1 = _spawn("extract", small, work / "m1", 1, 1, 0, 1)
        m4 = _spawn("extract", large, work / "m4", 1, 1, 0, 1)
        print("\npeak resident memory, one core")
        print(f"  {m1['frames']:5d} frames: {m1['peak_rss_mib']:7.1f} MiB")
        print(f"  {m4['frames']:5d} frames: {m4['peak_rss_mib']:7.1f} MiB   ({m4['peak_rss_mib'] - m1['peak_rss_mib']:+.1f} MiB for 4x the data)")
        verdict = "meets" if fps1 >= target else "BELOW"
        print(f"\nwhole pipeline on one core: {fps1:.1f} frames/s ({verdict} >= {target:.0f}, on a machine as fast as the one "
              f"where main made {BASELINE_FPS}); jobs=2 {fps2 / fps1:.2f}x one core "
              f"({'meets' if fps2 / fps1 >= TARGET_JOBS2 else 'BELOW'} >= {TARGET_JOBS2}x)")
        print("(shared machine: figures are noisy)")
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _main(argv: list[str]) -> None:
    kind = argv[0]
    if kind == "stages":
        result = _child_stages(argv[1])
    elif kind == "extract":
        result = _child_extract(argv[1], argv[2], int(argv[3]), bool(int(argv[4])), bool(int(argv[5])), len(argv) > 6 and bool(int(argv[6])))
    else:
        raise SystemExit(f"unknown child {kind}")
    print(json.dumps(result))


if __name__ == "__main__":
    _main(sys.argv[1:])
