"""The command line starts without loading the heavy modules: each command imports what it
uses when it runs, so ``peac --version`` and ``peac CMD --help`` answer at once."""

from __future__ import annotations

import json
import subprocess
import sys

HEAVY = ("matplotlib", "torch", "pandas", "scipy", "cv2", "rosbags", "peac.baselines", "peac.experiment", "peac.report",
         "peac.synth", "peac.check", "peac.importers", "peac.extract", "peac.follow", "peac.fetch")


def _loaded_after(args: list[str]) -> tuple[list[str], str]:
    code = ("import sys, json, peac.cli.main as m\n"
            f"sys.argv = ['peac', *{args!r}]\n"
            "try:\n    m.main()\nexcept SystemExit:\n    pass\n"
            "print(json.dumps(sorted(sys.modules)))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    *text, modules = out.stdout.strip().splitlines()
    return json.loads(modules), "\n".join(text)


def test_version_and_help_load_no_heavy_module():
    for args in (["--version"], ["--help"], ["import", "bag", "--help"], ["synth", "--help"]):
        modules, text = _loaded_after(args)
        heavy = sorted(m for m in modules if any(m == h or m.startswith(h + ".") for h in HEAVY))
        assert not heavy, (args, heavy)
        assert text  # it answered


def test_synth_help_names_the_presets():
    from peac.cli.commands.synth import PRESET_NAMES
    from peac.synth import PRESETS

    assert PRESET_NAMES == tuple(PRESETS)
