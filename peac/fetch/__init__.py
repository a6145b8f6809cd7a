"""``peac fetch``: a dataset release's archives, downloaded resumably, verified, unpacked safely.

- ``catalog``: the archive list (``configs/catalog.toml``) and the local lock file.
- ``download``: HTTP with Range resume, retry with backoff, mirrors, size and sha256 checks.
- ``unpack``: tar (gz, bz2, xz) and zip, every member checked, renamed into place whole.
- ``release``: ``fetch_release`` ties them together and runs ``peac check`` on the result.
- ``destination``: ``--dest``, else ``$PEAC_DATA``, else the user's data dir.
"""

from peac.fetch.destination import data_dir
from peac.fetch.download import sha256_of
from peac.fetch.catalog import Archive, Catalog, RetryPolicy, load_catalog, single_archive_catalog
from peac.fetch.release import FetchResult, default_root, fetch_release
from peac.fetch.unpack import unpack_archive, unpack_into_place

__all__ = [
    "Archive", "FetchResult", "Catalog", "RetryPolicy", "data_dir", "default_root", "unpack_archive",
    "fetch_release", "load_catalog", "sha256_of", "single_archive_catalog", "unpack_into_place",
]
