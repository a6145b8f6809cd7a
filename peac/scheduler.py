"""``--scheduler``: a Dask scheduler's address, checked before any work starts.

distributed takes nearly anything as an address and fails only when it connects, which
for a misspelt one is a traceback some 20 seconds later; here it is one line, at once.
"""

from __future__ import annotations

import re

from peac.errors import PeacError

# the transports distributed knows; a bare HOST:PORT means tcp
SCHEMES = ("tcp", "tls", "ws", "wss", "inproc", "ucx")
_ADDRESS = re.compile(r"(?:(?P<scheme>[A-Za-z][A-Za-z0-9+.-]*)://)?(?P<host>\[[0-9A-Fa-f:.]+\]|[^\s/:\[\]]+)(?::(?P<port>[^/]*))?/?")


def check_scheduler_address(address: str, where: str = "--scheduler") -> str:
    """``address`` if it is ``[SCHEME://]HOST:PORT`` with a known scheme and a port in 1-65535."""
    address = str(address).strip()
    if address.lower().startswith("inproc://"):  # an in-process cluster: no host or port to check
        return address
    m = _ADDRESS.fullmatch(address)
    hint = "give the scheduler's address as tcp://HOST:PORT (Dask's default port is 8786)"
    if not m:
        raise PeacError(f"{address!r} is not a Dask scheduler address; {hint}", path=where)
    scheme, port = m.group("scheme"), m.group("port")
    if scheme is not None and scheme.lower() not in SCHEMES:
        raise PeacError(f"{address!r}: unknown scheme {scheme!r} (known: {', '.join(SCHEMES)}); {hint}", path=where)
    if port is None or port == "":
        raise PeacError(f"{address!r} names no port; {hint}", path=where)
    if not port.isdigit() or not 1 <= int(port) <= 65535:
        raise PeacError(f"{address!r}: port {port!r} is not a number from 1 to 65535; {hint}", path=where)
    return address


def import_distributed(where: str = "--scheduler"):
    """Dask's ``distributed``, the optional dependency ``--scheduler`` runs on; one line if absent."""
    try:
        import distributed
    except ImportError:
        raise PeacError("needs Dask's distributed, which is not installed: pip install 'peac[dask]'", path=where) from None
    return distributed
