"""Synthetic PEAC: a physically modelled stand-in for the recorded dataset.

``synthesize(out, preset, seed, jobs)`` writes a dataset root in the canonical layout
(docs/dataset-format.md); docs/synthetic-data.md describes the models.
"""

from peac.synth.presets import PRESETS, Preset, get_preset
from peac.synth.writer import synthesize

__all__ = ["PRESETS", "Preset", "get_preset", "synthesize"]
