"""One module per ``peac`` command; ``cli.main`` imports them all."""
