"""docs/adding-a-descriptor.md, run: a descriptor is its module and one entry in ``peac/features/specs.py``.

A fresh interpreter loads the page's module as ``peac.features.cells`` and ``specs.py``
with the page's entry added after it, and nothing else edited. Then the modality list,
``describe``, the ``[descriptors]`` config, the extractor and the cache it writes, Table
1's order, the registry's single-modality baselines, ROPA's blocks and the fake method
data of ``peac.baselines.testing`` all hold the new modalities; the cached rows equal
the descriptor computed here by hand, and ``tests/test_features_specs.py`` passes with
the new entry in the table.
"""

import json
import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pyarrow.parquet as pq

from peac.dataset import Camera
from peac.features.crops import Pyramid, sample_patch
from peac.features.depth_image import DepthParams, depth_to_image
from peac.layout import Layout
from tests.fakedata import write_fake_dataset

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "adding-a-descriptor.md"

# Runs in a fresh interpreter: serve the page's module and the table with its entry, then
# ask every consumer.
PROBE = '''
import importlib.abc, importlib.machinery, importlib.util, json, sys
from pathlib import Path

MODULE, ENTRY, ROOT, CACHE = sys.argv[1:5]

class FromThePage(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def find_spec(self, name, path, target=None):
        if name == "peac.features.cells":
            return importlib.util.spec_from_loader(name, self)
        if name == "peac.features.specs":
            self.specs = importlib.machinery.PathFinder.find_spec(name, path).origin
            return importlib.util.spec_from_file_location(name, self.specs, loader=self)
        return None

    def create_module(self, spec):
        return None

    def exec_module(self, module):
        if module.__name__ == "peac.features.cells":
            source, origin = MODULE, "docs/adding-a-descriptor.md"
        else:
            source, origin = Path(self.specs).read_text() + "\\n" + ENTRY, self.specs
        exec(compile(source, origin, "exec"), module.__dict__)

sys.meta_path.insert(0, FromThePage())

import numpy as np
from peac.baselines.registry import TABLE1_ORDER, get_method, load_methods
from peac.baselines.testing import feature_data
from peac.errors import PeacError
from peac.extract import extract_dataset
from peac.features import MODALITIES, FeatureExtractor, describe

facts = {"modalities": MODALITIES, "table1": list(TABLE1_ORDER), "methods": list(load_methods())}
facts["describe"] = list(describe("CELLS-D", np.zeros((3, 32, 16), np.uint8)).shape)
fx = FeatureExtractor()
facts["extractor"] = fx.modalities
facts["config"] = fx.config["cells"]
facts["override"] = FeatureExtractor({"cells": {"cells": [1, 2]}}).modalities[3]
try:
    FeatureExtractor({"cells": {"cells": [3, 4]}})
except PeacError as exc:
    facts["bad"] = str(exc)
data = feature_data(n_frames=24)
facts["fake_layout"] = [list(m[:2]) for m in data.features.modalities]
single = get_method("CELLS-D")().fit(data)
facts["single"] = [list(single.modalities), list(single.score(data).shape)]
facts["ropa"] = sorted(get_method("ROPA")().fit(data).modality_weights())
facts["cache"] = str(extract_dataset(ROOT, CACHE, progress=False).cache_dir)
import pytest
class Passed:
    ids = []
    def pytest_runtest_logreport(self, report):
        if report.when == "call" and report.passed:
            self.ids.append(report.nodeid.split("::")[-1])
facts["contract"] = int(pytest.main(["-q", "-p", "no:cacheprovider", "tests/test_features_specs.py"], plugins=[Passed()]))
facts["contract_cells"] = sorted(i for i in Passed.ids if "[CELLS]" in i)
print(json.dumps(facts))
'''


def page_block(first_line: str) -> str:
    """The python block of the page that starts with the comment ``first_line``."""
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    found = [b for b in blocks if b.startswith(first_line + "\n")]
    assert len(found) == 1, f"{DOC.name} has no single block starting {first_line!r}"
    return found[0]


def cell_contrast_by_hand(patch: np.ndarray, cells=(2, 4)) -> np.ndarray:
    h, w = patch.shape
    ch, cw = h // cells[1], w // cells[0]
    means = [patch[r * ch:(r + 1) * ch, c * cw:(c + 1) * cw].astype(np.float64).mean()
             for r in range(cells[1]) for c in range(cells[0])]
    row = np.array(means) - np.mean(means)
    norm = np.linalg.norm(row)
    return row / norm if norm > 1e-12 else row


def test_a_new_descriptor_is_its_module_and_one_entry(tmp_path):
    root = write_fake_dataset(tmp_path / "data", instances={1: 1}, n_frames=3, size=(64, 48))
    module, entry = page_block("# peac/features/cells.py"), page_block("# peac/features/specs.py")
    proc = subprocess.run([sys.executable, "-c", PROBE, module, entry, str(root), str(tmp_path / "cache")],
                          cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    facts = json.loads(proc.stdout.strip().splitlines()[-1])

    six = ["HOG", "LBP", "GIST", "HOG-D", "LBP-D", "GIST-D"]
    layout = [["HOG", "color"], ["LBP", "color"], ["GIST", "color"], ["CELLS", "color"],
              ["HOG-D", "depth"], ["LBP-D", "depth"], ["GIST-D", "depth"], ["CELLS-D", "depth"]]
    assert facts["modalities"] == layout
    assert facts["extractor"] == [m + [w] for m, w in zip(layout, [756, 1386, 512, 8] * 2)]
    assert facts["describe"] == [3, 8]
    # a section the TOML leaves out takes the spec's defaults, and is recorded in full
    assert facts["config"] == {"patch": [16, 32], "cells": [2, 4]}
    assert facts["override"] == ["CELLS", "color", 2]
    assert facts["bad"].endswith("cells.patch must be a multiple of cells.cells")
    # Table 1's order and the registry: one baseline per new modality, ROPA on every block
    assert facts["table1"][3:11] == [name for name, _ in layout]
    assert {"CELLS", "CELLS-D"} <= set(facts["methods"])
    assert facts["methods"].index("CELLS-D") < facts["methods"].index("Fusion")
    assert facts["single"] == [["CELLS-D"], [24 * 4]]
    assert facts["ropa"] == sorted(name for name, _ in layout)
    assert facts["fake_layout"] == layout
    # the descriptor contract ran on the new entry too, and it keeps it
    assert facts["contract"] == 0 and len(facts["contract_cells"]) >= 6, facts["contract_cells"]

    # the cache holds the new columns, and a cache of its own (the config names the folder)
    cache_dir = Path(facts["cache"])
    table = pq.read_table(cache_dir / "scenario1" / "instance_01.parquet")
    assert set(six + ["CELLS", "CELLS-D"]) <= set(table.column_names)
    meta = json.loads(next(iter(table.schema.metadata.values())))
    assert meta["feature_config"]["descriptors"]["cells"] == facts["config"]
    lay, camera = Layout(), Camera(width=64, height=48, cx=31.5, cy=23.5)
    inst = lay.instance_dir(root, 1, 1)
    rows = table.select(["frame", "x", "y", "w", "h", "CELLS", "CELLS-D"]).to_pylist()
    assert len(rows) > 0
    for frame in sorted({r["frame"] for r in rows}):
        color = cv2.imread(str(lay.color_path(inst, frame)), cv2.IMREAD_COLOR)
        depth = cv2.imread(str(lay.depth_path(inst, frame)), cv2.IMREAD_UNCHANGED)
        grey = Pyramid(cv2.cvtColor(color, cv2.COLOR_BGR2GRAY))
        depth8 = Pyramid(depth_to_image(depth, camera.depth_unit_m, DepthParams()))
        for r in (r for r in rows if r["frame"] == frame):
            box = (r["x"], r["y"], r["w"], r["h"])
            np.testing.assert_allclose(r["CELLS"], cell_contrast_by_hand(sample_patch(grey, box, (16, 32))), atol=1e-6)
            np.testing.assert_allclose(r["CELLS-D"], cell_contrast_by_hand(sample_patch(depth8, box, (16, 32))), atol=1e-6)
