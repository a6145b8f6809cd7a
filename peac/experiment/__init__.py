"""The experiment around the methods: the protocol and split (``protocol``), training
(``train``), evaluation into a report (``evaluation``), the alpha-beta sweep (``sweep``)
and ``reproduce``, which runs every stage in order and skips those that are up to date."""
