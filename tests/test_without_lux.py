"""Instances recorded without lux through train and eval: the methods that need lux (ROPA's
calibration context, ROPA+) are not run and say why in one line naming the instances; the
others train and evaluate; the sections split by light leave those instances out."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from peac.cache import load_features
from peac.errors import PeacError
from peac.experiment.evaluation import evaluate
from peac.experiment.sweep import sweep
from peac.experiment.train import train
from peac.extract import extract_dataset
from peac.lux import context_missing, instances_without_lux
from tests.fakedata import write_fake_dataset, write_fake_instance
from tests.test_experiment import EVERY_MODALITY, ropa_config, write_cache
from tests.test_extract import TinyExtractor, write_config

METHODS = ["ROPA", "Fusion", "HOG"]


def test_the_instances_without_lux_are_found_from_the_rows():
    keys = pd.DataFrame({"scenario": [1, 1, 2, 2, 3], "instance": [1, 1, 1, 1, 4],
                         "lux_norm": [0.2, float("nan"), float("nan"), float("nan"), float("nan")]})
    assert instances_without_lux(keys) == [(2, 1), (3, 4)]  # (1, 1) has a reading: not without lux
    assert context_missing([(2, 1), (3, 4)]) == "context missing: no lux recorded for scenario 2 instance 1, scenario 3 instance 4"


def test_a_training_instance_without_lux_leaves_only_the_methods_that_need_it_untrained(tmp_path):
    cache_dir = write_cache(tmp_path / "cache", instances={1: 4, 2: 1, 3: 1}, layout=EVERY_MODALITY, dark={(1, 1)})
    result = train(cache_dir, tmp_path / "run", ropa_config(), methods=METHODS, progress=False)
    assert sorted(result.trained) == ["Fusion", "HOG"]
    assert result.not_run == {"ROPA": "context missing: no lux recorded for scenario 1 instance 1 (training), which it needs"}
    evaluate(tmp_path / "run", cache_dir, tmp_path / "report", progress=False)
    report = (tmp_path / "report" / "report.md").read_text()
    assert "context missing: no lux recorded for scenario 1 instance 1 (training)" in report


def test_a_test_instance_without_lux_is_named_once_and_left_out_of_the_light_sections(tmp_path):
    cache_dir = write_cache(tmp_path / "cache", instances={1: 4, 2: 1, 3: 1}, layout=EVERY_MODALITY, dark={(2, 1)})
    result = train(cache_dir, tmp_path / "run", ropa_config(), methods=METHODS, progress=False)
    assert sorted(result.trained) == sorted(METHODS)  # the training instances have lux
    evaluate(tmp_path / "run", cache_dir, tmp_path / "report", progress=False)
    results = json.loads((tmp_path / "report" / "results.json").read_text())
    line = "context missing: no lux recorded for scenario 2 instance 1"
    assert results["context_missing"] == line
    assert results["methods"]["ROPA"]["status"] == "not run" and results["methods"]["ROPA"]["reason"].startswith(line)
    assert results["methods"]["Fusion"]["scenarios"]["2"]  # Fusion does not need lux: evaluated on Scenario II too
    report = (tmp_path / "report" / "report.md").read_text()
    assert report.count(f"**{line.capitalize()}**") == 1
    light = pd.read_csv(tmp_path / "report" / "accuracy_vs_light.csv")
    per_instance = pd.read_csv(tmp_path / "report" / "per_instance.csv")
    fusion = per_instance[per_instance["method"] == "Fusion"]
    lit = fusion[fusion["scenario"] != 2]["n_frames"].sum()
    assert light[light["method"] == "Fusion"]["n_frames"].sum() == lit  # the instance without lux is in no light bin
    # scoring in parallel leaves the same methods out: the same report
    evaluate(tmp_path / "run", cache_dir, tmp_path / "report2", progress=False, jobs=2)
    for name in ("results.json", "report.md", "table1.csv", "accuracy_vs_light.csv"):
        assert (tmp_path / "report" / name).read_bytes() == (tmp_path / "report2" / name).read_bytes(), name


def test_extract_keeps_an_instance_without_lux_with_nan_lux(tmp_path):
    root = write_fake_dataset(tmp_path / "data", instances={1: 2, 2: 1}, n_frames=4, size=(64, 48))
    write_fake_instance(root, 2, 1, n_frames=4, size=(64, 48), lux_sensor=False)
    summary = extract_dataset(root, tmp_path / "cache", feature_config_path=write_config(tmp_path / "f.toml", variant=0),
                              extractor_factory=TinyExtractor, progress=False)
    keys = load_features(summary.cache_dir, modalities=[]).keys
    assert instances_without_lux(keys) == [(2, 1)]
    lit = keys[keys["scenario"] == 1]
    assert lit["lux"].notna().all() and lit["lux_norm"].between(0, 1).all()


def test_the_sweep_refuses_training_instances_without_lux_in_one_line(tmp_path):
    cache_dir = write_cache(tmp_path / "cache", instances={1: 4, 2: 1, 3: 1}, layout=EVERY_MODALITY, dark={(1, 1)})
    with pytest.raises(PeacError, match=r"context missing: no lux recorded for scenario 1 instance 1 \(training\): "
                                        r"the sweep cross-validates ROPA, which needs lux"):
        sweep(cache_dir, tmp_path / "sweep", ropa_config(), progress=False)
