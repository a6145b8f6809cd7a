"""One module per ``peac`` command; ``peac.cli.main`` imports them all."""
