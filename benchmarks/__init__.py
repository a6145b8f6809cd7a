"""Speed benchmarks (`make bench`): each ``bench_*.py`` module has a ``run()`` that prints its figures."""
