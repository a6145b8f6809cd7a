"""Every benchmark module imports: ``make bench`` imports each one only when it runs it, so a
moved helper would otherwise first fail there."""

from __future__ import annotations

import importlib
import pkgutil

import pytest

import benchmarks

NAMES = sorted(m.name for m in pkgutil.iter_modules(benchmarks.__path__) if m.name.startswith("bench_"))


def test_there_are_benchmarks():
    assert {"bench_extract", "bench_follow", "bench_import", "bench_ropa_plus"} <= set(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_benchmark_module_imports_and_has_run(name):
    module = importlib.import_module(f"benchmarks.{name}")
    assert callable(module.run)
