"""``peac fetch``: download a dataset release (or one archive), verify, unpack, check."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import List, Optional

import typer

from peac.cli.app import command, console, err_console, one_line
from peac.errors import PeacError


@command("fetch")
def fetch(
    names: Optional[List[str]] = typer.Argument(None, help="Archives to fetch, by their name in the catalog (default: all)."),
    catalog_file: Path = typer.Option(None, "--catalog", help="Catalog file to use instead of configs/catalog.toml."),
    url: str = typer.Option(None, "--url", help="Fetch this one archive instead of a catalog's."),
    sha256: str = typer.Option("", "--sha256", help="Expected sha256 of the --url archive."),
    name: str = typer.Option(None, "--name", help="Dataset folder under DEST for --url (default: the archive's name)."),
    dest: Path = typer.Option(None, "--dest", help="Destination folder (default: $PEAC_DATA, else the user's data dir)."),
    layout_file: Path = typer.Option(None, "--layout", help="Layout config the unpacked data is checked against."),
    retries: int = typer.Option(None, "--retries", min=0, help="Retries per URL on connection errors and 5xx answers."),
    backoff: float = typer.Option(None, "--backoff", min=0.0, help="Seconds before the first retry; doubles each time."),
    full: bool = typer.Option(False, "--full", help="Decode every image when checking the unpacked data."),
):
    """Download a PEAC release resumably, verify its hashes, unpack it safely, and check it."""
    from peac.check import summary_table
    from peac.fetch import data_dir, fetch_release, load_catalog, single_archive_catalog
    from peac.fetch.release import fetch_error_if_unusable
    from peac.layout import Layout

    if url is not None:
        if names or catalog_file is not None:
            raise PeacError("--url fetches one archive; give no archive names or --catalog with it", path="peac fetch")
        catalog = single_archive_catalog(url, sha256, name)
    else:
        if sha256 or name:
            raise PeacError("--sha256 and --name go with --url", path="peac fetch")
        catalog = load_catalog(catalog_file)
    policy = catalog.policy
    if retries is not None:
        policy = replace(policy, retries=retries)
    if backoff is not None:
        policy = replace(policy, backoff_s=backoff)
    target = data_dir(dest)
    console.print(f"fetching {len(catalog.select(names))} archive(s) into {target}", markup=False, highlight=False)

    warn = lambda text: err_console.print(f"warning: {one_line(text)}", markup=False, highlight=False, soft_wrap=True)
    result = fetch_release(
        catalog, target, names or None, layout=Layout.load(layout_file), policy=policy,
        progress=True, warn=warn, full_check=full,
    )
    for st in result.archives:
        how = "downloaded" if st.downloaded else "already there"
        console.print(f"{st.path.name}: {how}, sha256 {st.sha256} ({_verified(st.verified_by)})", markup=False, highlight=False, soft_wrap=True)
    console.print(f"{result.root}: {'unpacked' if result.unpacked else 'already unpacked from these archives'}", markup=False, highlight=False)
    if result.report is not None:
        console.print(summary_table(result.report))
        for problem in result.report.problems:
            console.print(one_line(str(problem)), markup=False, highlight=False, soft_wrap=True)
    fetch_error_if_unusable(result)
    console.print(f"dataset ready: {result.root}", markup=False, highlight=False)


def _verified(source: str) -> str:
    return {
        "catalog": "verified against the catalog",
        "given": "verified against --sha256",
        "lock": "verified against the lock file",
        "computed": "NOT verified: no hash to check against",
    }[source]
