"""`peac import labels`: COCO, CVAT, YOLO and MOT files to boxes.csv, with their frame-matching rules."""

from __future__ import annotations

import json

import pandas as pd
import pytest
from typer.testing import CliRunner

import peac.cli.main  # noqa: F401  (registers every command)
from peac.cli.app import app
from peac.check import check_dataset
from peac.errors import PeacError
from peac.importers.labels import import_labels, ranges
from tests.fakedata import write_fake_dataset

W, H, N = 160, 120, 12
MATE = {f: (10.0 + 5 * f, 20.0, 30.0, 80.0) for f in range(N) if f != 5}  # the followed person (track 1), gone in frame 5
OTHER = {f: (100.0, 30.0, 25.0, 60.0) for f in (3, 4, 6)}  # a passer-by (track 2)


@pytest.fixture
def root(tmp_path):
    r = write_fake_dataset(tmp_path / "root", instances={1: 1}, n_frames=N, size=(W, H))
    (r / "scenario1" / "instance_01" / "boxes.csv").write_text("frame,x,y,w,h\n")
    return r


def _coco(path, people, size=(W, H), extra=()):
    images = [{"id": 100 + f, "file_name": f"color/{f:06d}.png", "width": size[0], "height": size[1]} for f in range(N)]
    anns = []
    for track, boxes in people.items():
        for f, box in boxes.items():
            anns.append({"id": len(anns), "image_id": 100 + f, "category_id": 1, "bbox": list(box), "iscrowd": 0,
                         "attributes": {"track_id": track, "occluded": False}})
    anns.append({"id": 999, "image_id": 101, "category_id": 3, "bbox": [0, 0, 10, 10], "iscrowd": 0})  # a car
    anns.extend(extra)
    path.write_text(json.dumps({"images": images, "annotations": anns,
                                "categories": [{"id": 1, "name": "person"}, {"id": 3, "name": "car"}]}))
    return path


def _cvat(path, people):
    tracks = []
    for track, boxes in people.items():
        rows = []
        for f in range(N):
            if f in boxes:
                x, y, w, h = boxes[f]
                rows.append(f'<box frame="{f}" outside="0" occluded="{int(f == 2)}" keyframe="1" xtl="{x}" ytl="{y}" '
                            f'xbr="{x + w}" ybr="{y + h}" z_order="0"></box>')
            elif f == 5:  # CVAT marks the frames a track is out of view with outside="1"
                rows.append(f'<box frame="{f}" outside="1" occluded="0" keyframe="1" xtl="0" ytl="0" xbr="1" ybr="1"></box>')
        tracks.append(f'<track id="{track}" label="person" source="manual">{"".join(rows)}</track>')
    tracks.append('<track id="9" label="car"><box frame="1" outside="0" xtl="0" ytl="0" xbr="5" ybr="5"/></track>')
    path.write_text('<?xml version="1.0" encoding="utf-8"?><annotations><version>1.1</version><meta><task>'
                    f'<size>{N}</size><mode>interpolation</mode><start_frame>0</start_frame><stop_frame>{N - 1}</stop_frame>'
                    f'<frame_filter></frame_filter></task></meta>{"".join(tracks)}</annotations>')
    return path


def _yolo(folder, people):
    folder.mkdir()
    (folder / "classes.txt").write_text("car\nperson\n")
    for f in range(N):
        lines = []
        for track, boxes in people.items():
            if f in boxes:
                x, y, w, h = boxes[f]
                lines.append(f"1 {(x + w / 2) / W:.6f} {(y + h / 2) / H:.6f} {w / W:.6f} {h / H:.6f} {track}")
        lines.append("0 0.5 0.5 0.1 0.1 7")  # a car
        (folder / f"{f:06d}.txt").write_text("\n".join(lines) + "\n")
    return folder


def _mot(path, people):
    rows = []
    for track, boxes in people.items():
        for f, (x, y, w, h) in boxes.items():
            rows.append(f"{f + 1},{track},{x},{y},{w},{h},1,1,1.0")  # MOT frames count from 1
    rows.append("2,8,0,0,10,10,0,1,1.0")  # conf 0: ignored in ground truth
    rows.append("3,9,0,0,10,10,1,3,1.0")  # class 3: a car
    path.write_text("\n".join(rows) + "\n")
    return path


WRITERS = {"coco": lambda d, p: _coco(d / "ann.json", p), "cvat": lambda d, p: _cvat(d / "ann.xml", p),
           "yolo": lambda d, p: _yolo(d / "labels", p), "mot": lambda d, p: _mot(d / "gt.txt", p)}


def _boxes(root):
    return pd.read_csv(root / "scenario1" / "instance_01" / "boxes.csv")


def _as_dict(df):
    return {int(r.frame): (r.x, r.y, r.w, r.h) for r in df.itertuples()}


@pytest.mark.parametrize("fmt", ["coco", "cvat", "yolo", "mot"])
def test_each_format_gives_the_teammates_boxes(tmp_path, root, fmt):
    single = WRITERS[fmt](tmp_path, {1: MATE})
    r = import_labels(single, root, 1, 1, fmt)
    got = _as_dict(_boxes(root))
    assert sorted(got) == sorted(MATE) and r.labelled == len(MATE) and r.frames == N
    for f, box in MATE.items():
        assert got[f] == pytest.approx(box, abs=0.01)
    assert check_dataset(root, scenarios=[1]).ok


@pytest.mark.parametrize("fmt", ["coco", "cvat", "yolo", "mot"])
def test_several_people_need_a_track_and_the_track_picks_the_teammate(tmp_path, root, fmt):
    both = WRITERS[fmt](tmp_path, {1: MATE, 2: OTHER})
    with pytest.raises(PeacError, match=r"more than one person in frames 3-4, 6 \(tracks 1, 2\): pick the teammate with --track"):
        import_labels(both, root, 1, 1, fmt)
    assert _boxes(root).empty  # nothing written
    import_labels(both, root, 1, 1, fmt, track="1")
    assert sorted(_as_dict(_boxes(root))) == sorted(MATE)
    import_labels(both, root, 1, 1, fmt, track="2")
    got = _as_dict(_boxes(root))
    assert sorted(got) == sorted(OTHER) and all(got[f] == pytest.approx(OTHER[f], abs=0.01) for f in OTHER)


def test_labels_for_missing_frames_and_boxes_outside_the_image_are_errors(tmp_path, root):
    beyond = {**MATE, 12: (1.0, 1.0, 5.0, 5.0), 13: (1.0, 1.0, 5.0, 5.0)}
    with pytest.raises(PeacError, match="labels for frames that do not exist in instance_01: 12-13 .it has frames 0-11"):
        import_labels(_mot(tmp_path / "gt.txt", {1: beyond}), root, 1, 1, "mot")
    wide = {**MATE, 7: (150.0, 20.0, 30.0, 80.0)}
    with pytest.raises(PeacError, match=r"boxes outside the 160x120 image \(--no-clip\) or of no size in frames 7 \(frame 7: x=150"):
        import_labels(_cvat(tmp_path / "a.xml", {1: wide}), root, 1, 1, "cvat", clip=False)
    # a box past the border by less than a pixel (tool rounding) is clipped to it
    edge = {**MATE, 7: (130.0, 20.0, 30.4, 80.0)}
    import_labels(_cvat(tmp_path / "b.xml", {1: edge}), root, 1, 1, "cvat", clip=False)
    assert _as_dict(_boxes(root))[7] == (130.0, 20.0, 30.0, 80.0)
    with pytest.raises(PeacError, match="labelled at 320x240 but frame 0 is 160x120"):
        import_labels(_coco(tmp_path / "big.json", {1: MATE}, size=(320, 240)), root, 1, 1, "coco")
    with pytest.raises(PeacError, match="no category named 'teammate'"):
        import_labels(_coco(tmp_path / "c.json", {1: MATE}), root, 1, 1, "coco", label="teammate")
    with pytest.raises(PeacError, match="no track 5 .tracks: 1"):
        import_labels(_mot(tmp_path / "gt2.txt", {1: MATE}), root, 1, 1, "mot", track="5")
    (tmp_path / "bad.xml").write_text("<annotations><track")
    with pytest.raises(PeacError, match="not valid XML"):
        import_labels(tmp_path / "bad.xml", root, 1, 1, "cvat")


def test_cli_labels_errors_are_one_line_and_exit_2(tmp_path, root):
    both = _mot(tmp_path / "gt.txt", {1: MATE, 2: OTHER})
    args = ["import", "labels", str(both), "--root", str(root), "--scenario", "1", "--instance", "1", "--format", "mot"]
    out = CliRunner().invoke(app, args)
    assert out.exit_code == 2 and out.output.startswith(f"error: {both}: more than one person") and len(out.output.strip().splitlines()) == 1
    ok = CliRunner().invoke(app, args + ["--track", "1"])
    assert ok.exit_code == 0, ok.output
    assert f"{len(MATE)} of {N} frames have a box (track 1)" in ok.output
    missing = CliRunner().invoke(app, args[:-6] + ["--root", str(root), "--scenario", "1", "--instance", "4", "--format", "mot"])
    assert missing.exit_code == 2 and "no such instance" in missing.output


def test_ranges():
    assert ranges([7, 1, 2, 3, 9, 10]) == "1-3, 7, 9-10"
    assert ranges(range(0, 40, 2)).endswith("and 12 more")


def test_a_cvat_task_that_skips_frames_is_refused(tmp_path, root):
    xml = _cvat(tmp_path / "a.xml", {1: MATE})
    xml.write_text(xml.read_text().replace("<frame_filter></frame_filter>", "<frame_filter>step=2</frame_filter>"))
    with pytest.raises(PeacError, match="frame filter 'step=2'"):
        import_labels(xml, root, 1, 1, "cvat")


# --- issue: real label files --------------------------------------------------------------
def _boxes_text(root):
    return (root / "scenario1" / "instance_01" / "boxes.csv").read_text()


def _yolov8(tmp_path, names_yaml, person_class):
    """The Ultralytics layout: DATASET/data.yaml and DATASET/labels/train/*.txt, no classes.txt."""
    ds = tmp_path / "ds"
    folder = ds / "labels" / "train"
    folder.mkdir(parents=True)
    (ds / "data.yaml").write_text(f"path: ../datasets/ours\ntrain: images/train\nval: images/val\n{names_yaml}\n")
    for f, (x, y, w, h) in MATE.items():
        (folder / f"{f:06d}.txt").write_text(f"{person_class} {(x + w / 2) / W:.6f} {(y + h / 2) / H:.6f} {w / W:.6f} {h / H:.6f}\n"
                                             f"0 0.5 0.5 0.1 0.1\n")
    return folder


@pytest.mark.parametrize("names", ["names: ['car', 'bus', 'person']", "names:\n  - car\n  - bus\n  - person",
                                   "names:\n  0: car\n  1: bus\n  2: \"person\""])
def test_yolov8_data_yaml_names_are_read(tmp_path, root, names):
    folder = _yolov8(tmp_path, names, 2)
    r = import_labels(folder, root, 1, 1)  # --format found from the folder
    assert r.labelled == len(MATE) and sorted(_as_dict(_boxes(root))) == sorted(MATE)


def test_an_empty_result_never_replaces_good_labels(tmp_path, root):
    good = _mot(tmp_path / "gt.txt", {1: MATE})
    import_labels(good, root, 1, 1, "mot")
    before = _boxes_text(root)
    # YOLO without any names file and a --label that is not COCO's person: an error naming where it looked
    folder = _yolov8(tmp_path, "nc: 3", 2)
    (tmp_path / "ds" / "data.yaml").unlink()
    with pytest.raises(PeacError, match=r"no class named 'teammate': no class names file found \(looked for .*classes.txt, .*obj.names, .*data.yaml"):
        import_labels(folder, root, 1, 1, "yolo", label="teammate")
    # a MOT file with no person rows (all cars): refused, boxes.csv kept
    cars = tmp_path / "cars.txt"
    cars.write_text("".join(f"{f + 1},3,10,10,20,20,1,3,1.0\n" for f in range(N)))
    with pytest.raises(PeacError, match="no person box matched .* holds 11 box.es. and is kept: .* --force"):
        import_labels(cars, root, 1, 1, "mot")
    # a CVAT file whose tracks carry another label: the label list is in the error
    with pytest.raises(PeacError, match=r"no label named 'teammate' \(labels: car, person\)"):
        import_labels(_cvat(tmp_path / "a.xml", {1: MATE}), root, 1, 1, "cvat", label="teammate")
    assert _boxes_text(root) == before
    out = CliRunner().invoke(app, ["import", "labels", str(cars), "--root", str(root), "--scenario", "1", "--instance", "1"])
    assert out.exit_code == 2 and "is kept" in out.output and _boxes_text(root) == before
    import_labels(cars, root, 1, 1, "mot", force=True)
    assert _boxes(root).empty


def test_mot_boxes_past_the_edge_are_clipped_and_mostly_hidden_ones_dropped(tmp_path, root):
    people = {**MATE, 7: (140.0, 20.0, 30.0, 80.0), 8: (-20.0, 10.0, 30.0, 80.0), 9: (150.0, 20.0, 50.0, 80.0)}
    r = import_labels(_mot(tmp_path / "gt.txt", {1: people}), root, 1, 1, "mot")
    got = _as_dict(_boxes(root))
    assert got[7] == (140.0, 20.0, 20.0, 80.0) and got[8] == (0.0, 10.0, 10.0, 80.0)
    assert 9 not in got  # 10 of its 50 px inside the image: below MIN_VISIBLE (25 %), dropped
    assert r.clipped == 2 and r.hidden == 1
    assert any("2 box(es) ran past the image edge" in n for n in r.notes)
    with pytest.raises(PeacError, match=r"\(--no-clip\)"):
        import_labels(_mot(tmp_path / "gt2.txt", {1: people}), root, 1, 1, "mot", clip=False)


def test_bom_files_duplicate_coco_ids_and_track_one_point_zero(tmp_path, root):
    mot = _mot(tmp_path / "gt.txt", {1: MATE})
    mot.write_bytes(b"\xef\xbb\xbf" + mot.read_bytes())  # saved by a Windows editor
    assert import_labels(mot, root, 1, 1, "mot", track="1.0").labelled == len(MATE)  # --track 1.0 is track 1
    folder = _yolo(tmp_path / "y", {1: MATE})
    for f in folder.glob("*.txt"):
        f.write_bytes(b"\xef\xbb\xbf" + f.read_bytes())
    assert import_labels(folder, root, 1, 1, "yolo").labelled == len(MATE)
    coco = _coco(tmp_path / "ann.json", {1: MATE})
    doc = json.loads(coco.read_text())
    doc["images"][4]["id"] = doc["images"][3]["id"]  # frames 3 and 4 share an id
    coco.write_text(json.dumps(doc))
    with pytest.raises(PeacError, match="two images have id 103 .'color/000003.png' and 'color/000004.png'."):
        import_labels(coco, root, 1, 1, "coco")


HOSTILE = {
    "coco": ['[]', '{"images": 3, "annotations": []}', '{"images": [1], "annotations": []}',
             '{"images": [{"id": [1], "file_name": "1.png"}], "annotations": [{"image_id": [1], "category_id": 1, "bbox": [1, 1, 2, 2]}], "categories": [{"id": 1, "name": "person"}]}',
             '{"images": [{"id": 1, "file_name": "1.png", "width": "wide", "height": 3}], "annotations": [], "categories": [{"id": 1, "name": "person"}]}',
             '{"images": [{"id": 1, "file_name": {"a": 1}}], "annotations": [{"image_id": 1, "category_id": 1, "bbox": [1, 1, 2, 2]}], "categories": [{"id": 1, "name": "person"}]}',
             '{"images": [], "annotations": [5], "categories": ["person"]}', "[" * 100000],
    "cvat": ['<annotations><image name="1.png" width="x" height="3"><box label="person"/></image></annotations>',
             '<annotations><track id="1" label="person"><box frame="1e400" xtl="0" ytl="0" xbr="1" ybr="1"/></track></annotations>',
             '<annotations><image name="7.png"><box label="person" xtl="nan" ytl="0" xbr="1" ybr="1"/></image></annotations>'],
    "mot": ["inf,1,0,0,10,10,1,1,1", "nan,1,0,0,10,10", "1,1,nan,0,10,10,1,1,1", '"' + "x" * 200000, "1,1,1e400,0,10,10,1,1,1"],
}


@pytest.mark.parametrize("fmt", sorted(HOSTILE))
def test_files_the_importer_does_not_expect_are_one_line_errors(tmp_path, root, fmt):
    for k, text in enumerate(HOSTILE[fmt]):
        path = tmp_path / f"f{k}.{ {'coco': 'json', 'cvat': 'xml', 'mot': 'txt'}[fmt] }"
        path.write_text(text)
        out = CliRunner().invoke(app, ["import", "labels", str(path), "--root", str(root), "--scenario", "1", "--instance", "1"])
        lines = out.output.strip().splitlines()
        assert out.exit_code == 2 and isinstance(out.exception, SystemExit), (text[:80], out.output, out.exception)
        assert len(lines) == 1 and lines[0].startswith(f"error: {path}: "), (text[:80], out.output)
    yolo = tmp_path / "yolo"
    yolo.mkdir()
    (yolo / "000001.txt").write_text("inf 0.5 0.5 0.1 0.1\n")
    out = CliRunner().invoke(app, ["import", "labels", str(yolo), "--root", str(root), "--scenario", "1", "--instance", "1"])
    assert out.exit_code == 2 and "line 1: not numbers" in out.output
