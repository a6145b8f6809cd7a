"""Metrics (``metrics``, a registry of per-instance figures), Table 1 (``tables``), figures drawn
from CSVs (``figures``, ``drawing``), the adaptation section (``adaptation*``) and ``report.md``
(``page``); ``names`` holds the file names of a report folder."""
