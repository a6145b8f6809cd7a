"""peac: the dataset side of the PEAC benchmark (layout, index, synthetic data, features, cache)."""

__version__ = "0.1.0"
