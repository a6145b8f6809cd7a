"""Experiment configs: every bad key or value is one line naming where it came from."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from peac.cli.main import app
from peac.config import default_config_path
from peac.errors import PeacError
from peac.experiment.protocol import load_experiment_config

SHIPPED = str(default_config_path("experiment"))


@pytest.mark.parametrize("item,message", [
    ("nosuch.key=3", "--set nosuch.key=3: unknown table [nosuch] (known: claims, methods, metrics, paper, protocol, report, sweep)"),
    ("protocol.nosuch=3", "--set protocol.nosuch=3: unknown key nosuch in [protocol] (known: held_out, test_scenarios, "
                          "train_frames, train_scenario)"),
    ("protocol=3", "--set protocol=3: [protocol] must be a table, not 3"),
    ("methods.NoSuchMethod.alpha=1", "--set methods.NoSuchMethod.alpha=1: [methods.NoSuchMethod]: no method of that name (see `peac methods`)"),
    ("methods.HOG.alpah=1", "--set methods.HOG.alpah=1: [methods.HOG]: unknown parameter(s) alpah (known: alpha, beta, "
                            "max_iter, tol)"),
    ("methods.HOG.alpha=-1", "--set methods.HOG.alpha=-1: [methods.HOG]: alpha must be a finite number >= 0, got -1.0"),
    ("methods.HOG.alpha='big'", "--set methods.HOG.alpha='big': [methods.HOG]: alpha must be a number, not 'big'"),
    ("methods.SRAL.max_iter=2.5", "--set methods.SRAL.max_iter=2.5: [methods.SRAL]: max_iter must be an integer, not 2.5"),
    ("protocol.train_frames=2.5", "--set protocol.train_frames=2.5: protocol.train_frames must be an integer, not 2.5"),
    ('protocol.train_frames="100"', "--set protocol.train_frames=\"100\": protocol.train_frames must be an integer, "
                                    "not '100'"),
    ("protocol.train_frames=true", "--set protocol.train_frames=true: protocol.train_frames must be an integer, not True"),
    ("metrics.confidence=2", "--set metrics.confidence=2: metrics.confidence must be in (0, 1)"),
    ("metrics.iou_threshold=nan", "--set metrics.iou_threshold=nan: metrics.iou_threshold must be a finite number, not nan"),
    ("report.weights_method=3", "--set report.weights_method=3: report.weights_method must be a string, not 3"),
])
def test_bad_set_items_name_the_item(item, message):
    with pytest.raises(PeacError) as err:
        load_experiment_config(None, [item])
    assert str(err.value) == message


def test_good_set_items_still_work():
    cfg = load_experiment_config(None, ["protocol.train_frames=200", "methods.HOG.alpha=0.5", "metrics.confidence=0.9",
                                        "methods.ROPA.alpha=1"])
    assert cfg["protocol"]["train_frames"] == 200 and cfg["methods"]["HOG"]["alpha"] == 0.5


def test_misspelt_table_in_a_file_names_the_file(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text("[protocl]\ntrain_frames = 100\n")
    with pytest.raises(PeacError) as err:
        load_experiment_config(path)
    assert str(err.value) == f"{path}: unknown table [protocl] (known: claims, methods, metrics, paper, protocol, report, sweep)"


def test_bad_value_in_a_file_is_blamed_on_the_file_not_on_the_set(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text("[protocol]\ntrain_frames = 2.5\n")
    with pytest.raises(PeacError) as err:
        load_experiment_config(path, ["metrics.seed=1"])
    assert str(err.value) == f"{path}: protocol.train_frames must be an integer, not 2.5"


def test_invalid_utf8_config_is_one_line(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_bytes(b"[protocol]\n# caf\xe9\ntrain_frames = 100\n")
    with pytest.raises(PeacError) as err:
        load_experiment_config(path)
    assert str(err.value).startswith(f"{path}: not valid UTF-8 (") and "\n" not in str(err.value)


@pytest.mark.parametrize("args", [["--set", "nosuch.key=3"], ["--set", "methods.HOG.alpha=-1"]])
def test_train_refuses_at_once_in_one_line(tmp_path, args):
    result = CliRunner().invoke(app, ["train", "--cache", str(tmp_path), "--out", str(tmp_path / "run"), *args])
    assert result.exit_code == 2, result.output
    assert result.stderr.strip().splitlines() == [f"error: --set {args[1]}: " + result.stderr.split(": ", 2)[2].strip()]
    assert "Traceback" not in result.output and SHIPPED not in result.stderr
