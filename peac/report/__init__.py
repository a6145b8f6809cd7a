"""Metrics (``metrics``), Table 1 (``tables``), figures drawn from CSVs (``figures``) and
``report.md`` (``report``); ``names`` holds the file names of a report folder."""
