from __future__ import annotations

import pytest

from tests.fakedata import write_fake_dataset


@pytest.fixture
def fake_root(tmp_path):
    """A small recorded-style dataset root in the canonical layout."""
    return write_fake_dataset(tmp_path / "peac")
