"""Entry point of the ``peac`` console script."""

from __future__ import annotations

import importlib
import pkgutil

import cli.commands
from cli.app import app


def load_commands() -> None:
    """Import every module in ``cli/commands`` so each registers its command."""
    for mod in sorted(pkgutil.iter_modules(cli.commands.__path__), key=lambda m: m.name):
        importlib.import_module(f"cli.commands.{mod.name}")


load_commands()


def main() -> None:
    app(prog_name="peac")


if __name__ == "__main__":
    main()
