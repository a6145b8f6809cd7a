"""Where ``peac fetch`` puts things: ``--dest``, else ``$PEAC_DATA``, else the user's data dir.

Under the destination:

    DEST/downloads/<archive>          verified archives (kept so a rerun can verify instead of download)
    DEST/downloads/.<archive>.part    a download in progress (resumed on the next run)
    DEST/peac-fetch.lock.json         hashes computed for archives the catalog gives none for
    DEST/<root>/                      the unpacked dataset root (e.g. DEST/PEAC)
"""

from __future__ import annotations

import os
from pathlib import Path

import platformdirs

ENV_VAR = "PEAC_DATA"
LOCK_NAME = "peac-fetch.lock.json"


def data_dir(dest: str | os.PathLike | None = None) -> Path:
    """The destination folder (not created here: nothing touches the disk until a fetch runs)."""
    if dest is not None:
        return Path(dest).expanduser()
    env = os.environ.get(ENV_VAR)
    if env:
        return Path(env).expanduser()
    return Path(platformdirs.user_data_dir("peac", appauthor=False))


def downloads_dir(dest: Path) -> Path:
    return Path(dest) / "downloads"


def lock_path(dest: Path) -> Path:
    return Path(dest) / LOCK_NAME
