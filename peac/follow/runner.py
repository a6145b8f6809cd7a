"""``peac follow``: every chosen method follows the person through every chosen test instance.

One closed-loop run (an *episode*) per (method, scenario, instance), run by
``peac.follow.episodes``: the methods of one instance side by side, in one worker (``--jobs``
runs instances in parallel processes). This module chooses the episodes, skips those already
done, hands out the work and writes the files.

OUT/ receives
- ``follow_trajectories/<method>/scenarioK_instanceNN.csv``: one row per step;
- ``.../scenarioK_instanceNN.json``: what the episode was run with (for resuming);
- ``.../scenarioK_instanceNN.png``: the top-down paths, losses marked;
- ``follow.csv``: one row per episode (``metrics.METRIC_COLUMNS``), computed from the
  trajectory files alone, so a resumed run writes the same bytes;
- ``follow.md``: the means per method and scenario.

An interrupted run resumes: an episode whose files record the same settings is not rerun.
With ``record``, RECORD/<method>/ becomes a dataset root of the closed-loop frames.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import json
import multiprocessing as mp
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import pandas as pd

from peac.atomic import atomic_open, read_json, write_json, write_text
from peac.baselines.registry import load_method
from peac.dataset import DatasetInfo, write_dataset_info
from peac.errors import PeacError
from peac.experiment.stamps import content_fingerprint, files_under
from peac.follow.controller import ControllerParams
from peac.follow.episodes import ORACLE, Episode, OracleMethod, run_episodes
from peac.follow.metrics import METRIC_COLUMNS, run_metrics
from peac.follow.perception import RunInputs, open_run
from peac.follow.plot import draw_episode
from peac.follow.tracker import TrackerParams
from peac.instance_writer import remove_dead_stagings, staged_instance
from peac.progress import progress_bar
from peac.workers import core_slots, one_core_worker
from peac.report.closed_loop_report import FOLLOW_CSV, TRAJ_DIR, scenario_means
from peac.report.tables import scenario_label
from peac.synth.camera import intrinsics
from peac.synth.writer import SYNTH_VERSION, TRUTH_FILE

FOLLOW_VERSION = "2"
FOLLOW_MD = "follow.md"


@dataclass
class FollowResult:
    out: Path
    table: pd.DataFrame
    ran: list[Episode] = field(default_factory=list)
    skipped: list[Episode] = field(default_factory=list)
    not_run: dict[str, str] = field(default_factory=dict)


# --- settings, files, resuming --------------------------------------------------------------
def settings(inputs: RunInputs, method: str, seed: int, tracker_p: TrackerParams, controller_p: ControllerParams,
             record: bool) -> dict:
    """What an episode's result depends on; an episode recorded with other settings is rerun."""
    run_dir = inputs.run_dir
    model = [] if method == ORACLE else files_under(run_dir / "models" / method)
    return json_roundtrip({
        "follow_version": FOLLOW_VERSION, "method": method, "seed": int(seed),
        "feature_config_hash": inputs.info["feature_config_hash"],
        "model": content_fingerprint(model, run_dir) if model else "",
        "dataset": {"preset": inputs.preset.name, "seed": inputs.dataset_seed},
        "tracker": asdict(tracker_p), "controller": asdict(controller_p), "record": bool(record),
        "max_gap_s": inputs.max_gap_s,  # the plot marks the losses
    })


def json_roundtrip(obj):
    return json.loads(json.dumps(obj, sort_keys=True, allow_nan=False))


def write_trajectory(path: Path, traj: pd.DataFrame) -> None:
    with atomic_open(path, "w") as fh:
        traj.to_csv(fh, index=False, float_format="%.4f", na_rep="", lineterminator="\n")


def read_trajectory(path: Path) -> pd.DataFrame:
    try:
        return pd.read_csv(path, keep_default_na=False, na_values=[""])
    except (OSError, ValueError) as exc:
        raise PeacError(f"unreadable trajectory ({exc})", path=path) from None


# --- one instance's episodes in a worker --------------------------------------------------------
_METHODS: dict = {}


def _method(inputs: RunInputs, name: str):
    if name == ORACLE:
        return OracleMethod(inputs.iou_threshold)
    key = (str(inputs.run_dir), name)
    if key not in _METHODS:
        _METHODS[key] = load_method(inputs.run_dir / "models" / name, expected_hash=inputs.info["feature_config_hash"])
    return _METHODS[key]


@dataclass(frozen=True)
class Task:
    """The episodes of one test instance that a worker runs side by side (``run_episodes``)."""

    run_dir: str
    out: str
    episodes: tuple[Episode, ...]
    seed: int
    tracker: TrackerParams
    controller: ControllerParams
    record: str | None
    settings: tuple[dict, ...]  # of each episode


def run_task(task: Task) -> list[Episode]:
    """Run the task's episodes and write each one's files (trajectory, settings, plot, recording)."""
    inputs = open_run(task.run_dir)
    first = task.episodes[0]
    methods = {ep.method: _method(inputs, ep.method) for ep in task.episodes}
    with contextlib.ExitStack() as stack:
        # each recording is built beside its place; an earlier one goes only once this one is in place
        record_tmp = {ep.method: stack.enter_context(staged_instance(_recorded_instance(Path(task.record), ep),
                                                                     tables=(TRUTH_FILE,)))
                      for ep in task.episodes} if task.record else {}
        trajs = run_episodes(inputs, first.scenario, first.instance, methods, task.seed, task.tracker, task.controller,
                             record_tmp)
    for ep, want in zip(task.episodes, task.settings):
        folder = Path(task.out) / TRAJ_DIR / ep.method
        folder.mkdir(parents=True, exist_ok=True)
        write_trajectory(folder / f"{ep.stem}.csv", trajs[ep.method])
        draw_episode(inputs, ep, read_trajectory(folder / f"{ep.stem}.csv"), folder / f"{ep.stem}.png")
        write_json(folder / f"{ep.stem}.json", want)  # last: the episode is complete
    return list(task.episodes)


def tasks_for(episodes: list[Episode], jobs: int) -> list[list[Episode]]:
    """The episodes to run side by side: those of one instance together (they share the frames
    their robots see alike), in the order given; with fewer instances than ``jobs``, the largest
    groups are halved until every worker has one (sharing is worth less than an idle core)."""
    groups: dict[tuple[int, int], list[Episode]] = {}
    for ep in episodes:
        groups.setdefault((ep.scenario, ep.instance), []).append(ep)
    out = list(groups.values())
    while len(out) < jobs and max(map(len, out), default=0) > 1:
        big = max(range(len(out)), key=lambda i: len(out[i]))
        half = (len(out[big]) + 1) // 2
        out[big:big + 1] = [out[big][:half], out[big][half:]]
    return out


def _done(out: Path, ep: Episode, want: dict, record: Path | None) -> bool:
    folder = out / TRAJ_DIR / ep.method
    js, csv, png = (folder / f"{ep.stem}{ext}" for ext in (".json", ".csv", ".png"))
    if not (js.is_file() and csv.is_file() and png.is_file()):
        return False
    try:
        have = read_json(js, "missing")
    except PeacError:
        return False
    if have != want:
        return False
    return record is None or _recorded_instance(record, ep).is_dir()


def _recorded_instance(record: Path, ep: Episode) -> Path:
    return record / ep.method / f"scenario{ep.scenario}" / f"instance_{ep.instance:02d}"


# --- the whole command --------------------------------------------------------------------------
def choose(inputs: RunInputs, methods: list[str] | None, scenarios: list[int] | None, runs: int | None):
    """The methods (trained ones, in the run's order; ``Oracle`` allowed) and the episodes."""
    trained = inputs.trained()
    not_run: dict[str, str] = {}
    if methods:
        asked = [m.strip() for item in methods for m in str(item).split(",") if m.strip()]
        known = set(inputs.info["methods"]) | {ORACLE}
        unknown = [m for m in asked if m not in known]
        if unknown:
            raise PeacError(f"the run has no method {', '.join(map(repr, unknown))}; it has {', '.join(inputs.info['methods'])}",
                            path=inputs.run_dir / "run.json")
        for m in asked:
            if m != ORACLE and m not in trained:
                not_run[m] = inputs.info["methods"][m].get("reason") or "not trained in this run"
        chosen = [m for m in trained if m in asked] + ([ORACLE] if ORACLE in asked else [])
    else:
        chosen = list(trained)
    test = inputs.test
    if scenarios:
        bad = sorted(set(scenarios) - {s for s, _ in test})
        if bad:
            raise PeacError(f"the run's test split has no scenario {', '.join(map(str, bad))}", path=inputs.run_dir / "run.json")
        test = [x for x in test if x[0] in set(scenarios)]
    if runs is not None:
        if runs < 1:
            raise PeacError(f"--runs must be at least 1, not {runs}")
        test = [x for x in test if sum(1 for y in test if y[0] == x[0] and y <= x) <= runs]
    return chosen, [Episode(m, s, i) for m in chosen for s, i in test], not_run


def follow(
    run: str | Path,
    out: str | Path,
    methods: list[str] | None = None,
    scenarios: list[int] | None = None,
    runs: int | None = None,
    seed: int = 0,
    jobs: int = 1,
    record: str | Path | None = None,
    tracker: TrackerParams | None = None,
    controller: ControllerParams | None = None,
    progress: bool = True,
) -> FollowResult:
    if jobs < 1:
        raise PeacError(f"--jobs must be at least 1, not {jobs}")
    tracker, controller = tracker or TrackerParams(), controller or ControllerParams()
    inputs = open_run(run)
    chosen, episodes, not_run = choose(inputs, methods, scenarios, runs)
    if not episodes:
        raise PeacError("nothing to follow: no trained method was chosen", path=inputs.run_dir / "run.json")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    record_dir = Path(record) if record is not None else None
    _remove_leftovers(out, record_dir)
    want = {m: settings(inputs, m, seed, tracker, controller, record_dir is not None) for m in chosen}
    todo, skipped = [], []
    for ep in episodes:
        (skipped if _done(out, ep, want[ep.method], record_dir) else todo).append(ep)
    # instance by instance, every method in turn: a partial run already compares the methods
    rank = {m: k for k, m in enumerate(chosen)}
    todo.sort(key=lambda e: (e.scenario, e.instance, rank[e.method]))
    tasks = [Task(str(inputs.run_dir), str(out), tuple(group), int(seed), tracker, controller,
                  str(record_dir) if record_dir else None, tuple(want[ep.method] for ep in group))
             for group in tasks_for(todo, jobs)]
    with progress_bar(progress, "following", total=len(todo)) as bar:
        if jobs == 1 or len(tasks) <= 1:
            for task in tasks:
                bar.describe(f"following: {task.episodes[0].stem} ({', '.join(e.method for e in task.episodes)})")
                run_task(task)
                bar.advance(len(task.episodes))
        else:
            ctx = mp.get_context("spawn")
            workers = min(jobs, len(tasks))
            with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=one_core_worker,
                                        initargs=(core_slots(ctx, workers), os.getpid())) as pool:
                futures = [pool.submit(run_task, t) for t in tasks]
                for fut in cf.as_completed(futures):
                    bar.advance(len(fut.result()))
    if record_dir is not None:
        _write_record_roots(inputs, record_dir, chosen, seed)
    table = follow_table(out, episodes, controller, inputs.max_gap_s)
    _write_outputs(out, table, chosen, not_run, inputs, seed)
    return FollowResult(out, table, ran=todo, skipped=skipped, not_run=not_run)


def _remove_leftovers(out: Path, record: Path | None) -> None:
    """Half-written recordings a killed run left behind (never read); those of a follow still
    running (its pid alive) are left alone."""
    if record is not None and record.is_dir():
        for folder in record.glob("*/scenario*"):
            remove_dead_stagings(folder)


def follow_table(out: Path, episodes: list[Episode], controller: ControllerParams, max_gap_s: float) -> pd.DataFrame:
    """follow.csv's rows, from the trajectory files."""
    rows = []
    for ep in episodes:
        traj = read_trajectory(out / TRAJ_DIR / ep.method / f"{ep.stem}.csv")
        rows.append({"method": ep.method, "scenario": ep.scenario, "instance": ep.instance,
                     **run_metrics(traj, controller.near_m, controller.far_m, max_gap_s)})
    return pd.DataFrame(rows, columns=["method", "scenario", "instance", *METRIC_COLUMNS])


def follow_markdown(means: pd.DataFrame, not_run: dict[str, str] | None = None) -> str:
    head = ("| method | scenario | runs | time to first loss (s) | in band (%) | distance error (m) | correct detections (%) "
            "| losses | re-acquisitions | collisions | path ratio | completes (%) |")
    lines = [head, "|" + " --- |" * 12]
    for r in means.itertuples(index=False):
        lines.append(
            f"| {r.method} | {scenario_label(r.scenario)} | {r.runs} | {r.time_to_first_loss_s:.1f} | {100 * r.in_band:.1f} "
            f"| {r.distance_error_m:.2f} | {100 * r.correct_detections:.1f} | {r.losses:.2f} | {r.reacquisitions:.2f} "
            f"| {r.collisions:.2f} | {r.path_ratio:.2f} | {100 * r.completes:.0f} |"
        )
    for name, reason in (not_run or {}).items():
        lines.append(f"| {name} | not run: {reason} |" + " |" * 10)
    return "\n".join(lines) + "\n"


def _write_outputs(out: Path, table: pd.DataFrame, chosen, not_run, inputs: RunInputs, seed: int) -> None:
    with atomic_open(out / FOLLOW_CSV, "w") as fh:
        table.to_csv(fh, index=False, float_format="%.4f", lineterminator="\n")
    means = scenario_means(table)
    text = (
        "# Following, closed loop\n\n"
        f"Run `{inputs.run_dir.name}` (feature config {inputs.info['feature_config_hash']}), synthetic preset "
        f"`{inputs.preset.name}` (dataset seed {inputs.dataset_seed}), sensor-noise seed {int(seed)}. "
        f"Lost: no correct detection for more than {inputs.max_gap_s:g} s (`metrics.max_gap_s` of the run's config, the "
        "open-loop report's losses). Means over the runs of each scenario; definitions in docs/follow.md.\n\n"
        + follow_markdown(means, not_run)
    )
    write_text(out / FOLLOW_MD, text)


def _write_record_roots(inputs: RunInputs, record: Path, methods: list[str], seed: int) -> None:
    p = inputs.preset
    for m in methods:
        root = record / m
        if not root.is_dir():
            continue
        write_dataset_info(root, DatasetInfo(
            name=f"PEAC-follow-{m}", version=SYNTH_VERSION, source="synthetic", fps=p.fps, camera=intrinsics(p.width, p.height),
            extra={"preset": p.name, "seed": inputs.dataset_seed, "synth_version": SYNTH_VERSION, "follow_method": m,
                   "follow_seed": int(seed)},
        ))
