"""``peac fetch``: a dataset release's archives, downloaded resumably, verified, unpacked safely.

- ``registry``: the archive list (``configs/registry.toml``) and the local lock file.
- ``download``: HTTP with Range resume, retry with backoff, mirrors, size and sha256 checks.
- ``unpack``: tar (gz, bz2, xz) and zip, every member checked, renamed into place whole.
- ``release``: ``fetch_release`` ties them together and runs ``peac check`` on the result.
- ``destination``: ``--dest``, else ``$PEAC_DATA``, else the user's data dir.
"""

from peac.fetch.destination import data_dir
from peac.fetch.download import sha256_of
from peac.fetch.registry import Archive, Registry, RetryPolicy, load_registry, single_archive_registry
from peac.fetch.release import FetchResult, default_root, fetch_release
from peac.fetch.unpack import unpack_archive, unpack_into_place

__all__ = [
    "Archive", "FetchResult", "Registry", "RetryPolicy", "data_dir", "default_root", "unpack_archive",
    "fetch_release", "load_registry", "sha256_of", "single_archive_registry", "unpack_into_place",
]
