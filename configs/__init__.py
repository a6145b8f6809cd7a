"""The shipped TOML configs; a package only so that an installed peac can find them."""
