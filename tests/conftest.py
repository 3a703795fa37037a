"""Shared fixtures: loopback servers standing in for the CellMap bucket.

Nothing here talks to anything but 127.0.0.1.
"""

from __future__ import annotations

import functools
import http.server
import ipaddress
import os
import socket
import threading
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Set by scripts/test (and so by CI), which installs every tool the suite uses: there a missing
#: tool is a failed install, and the tests that need it fail instead of skipping.
STRICT = os.environ.get("SITEGEN_STRICT_TESTS") == "1"


def missing_tool(reason: str, *, module_level: bool = False) -> None:
    """Skip a test whose tool (a browser, TeX, node) is not installed, or fail under STRICT."""
    if STRICT:
        pytest.fail(f"{reason} (scripts/test installs it)", pytrace=False)
    pytest.skip(reason, allow_module_level=module_level)


# ---------------------------------------------------------------------------------------------
# No traffic beyond the loopback interface: a test that would look up or connect to any other
# host is refused at the socket (as an unreachable host is, so the code under test goes its
# offline way) and then failed, naming the host. The crops' real bucket is never contacted.

_LOOPBACK_NAMES = {"localhost", ""}
_refused: list[str] = []


def _is_loopback(host) -> bool:
    """A name that needs no look-up beyond this machine: localhost, or a loopback address
    (127.0.0.0/8, ::1) written as one (not a name such as '127.example.org')."""
    name = host.decode() if isinstance(host, bytes) else str(host) if host is not None else ""
    if name in _LOOPBACK_NAMES:
        return True
    try:
        address = ipaddress.ip_address(name.split("%", 1)[0])
    except ValueError:
        return False
    return address.is_loopback or address.is_unspecified


_real_connect = socket.socket.connect
_real_connect_ex = socket.socket.connect_ex


def _guard_lookup(real):
    def guarded(host, *args, **kwargs):
        if not _is_loopback(host):
            _refused.append(f"lookup of {host}")
            raise socket.gaierror(socket.EAI_NONAME,
                                  f"the test suite reaches 127.0.0.1 only ({host})")
        return real(host, *args, **kwargs)
    return guarded


def _refuse(sock, address) -> None:
    if sock.family in (socket.AF_INET, socket.AF_INET6) and not _is_loopback(address[0]):
        _refused.append(f"connection to {address[0]}")
        raise ConnectionRefusedError(f"the test suite reaches 127.0.0.1 only ({address[0]})")


def _connect(self, address):
    _refuse(self, address)
    return _real_connect(self, address)


def _connect_ex(self, address):
    _refuse(self, address)
    return _real_connect_ex(self, address)


socket.getaddrinfo = _guard_lookup(socket.getaddrinfo)
socket.gethostbyname = _guard_lookup(socket.gethostbyname)
socket.gethostbyname_ex = _guard_lookup(socket.gethostbyname_ex)
socket.gethostbyaddr = _guard_lookup(socket.gethostbyaddr)
socket.socket.connect = _connect
socket.socket.connect_ex = _connect_ex


@pytest.fixture(autouse=True)
def _loopback_only():
    """Fail a test that tried to reach a host other than 127.0.0.1 (it was refused)."""
    del _refused[:]
    yield
    if _refused:
        tried = sorted(set(_refused))
        del _refused[:]
        pytest.fail(f"the test tried to reach beyond 127.0.0.1: {', '.join(tried)}",
                    pytrace=False)


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    """Files only, as the bucket serves them over HTTPS: a folder's URL is 404, not a listing
    (an object store lists nothing over plain HTTP; a reader that needs a listing fails there)."""

    def log_message(self, format, *args):  # noqa: A002 - the base class's name
        pass

    def list_directory(self, path):
        self.send_error(404, "no listing")
        return None


class _Backlogged(http.server.ThreadingHTTPServer):
    # A bucket takes many connections at once, as zarr's and fsspec's concurrent reads open
    # them; http.server's backlog of 5 would leave the rest to retry their connection (1 s).
    request_queue_size = 128
    daemon_threads = True


class _Server:
    """A loopback file server of ``folder``, files only; ``stop()`` takes it down (a bucket
    out of reach) for a test that needs that, and the fixture stops it in any case."""

    def __init__(self, folder: Path):
        handler = functools.partial(_QuietHandler, directory=str(folder))
        self._server = _Backlogged(("127.0.0.1", 0), handler)
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True)
        self._thread.start()
        self.base = f"http://127.0.0.1:{self._server.server_address[1]}"
        self._up = True

    def stop(self) -> None:
        if self._up:
            self._up = False
            self._server.shutdown()
            self._server.server_close()
            self._thread.join(timeout=5)


@pytest.fixture
def http_server(tmp_path):
    """Serve ``tmp_path / 'bucket'`` over HTTP on 127.0.0.1, files only (no folder listing);
    yields (folder, server), the server's URL being ``server.base``."""
    folder = tmp_path / "bucket"
    folder.mkdir()
    server = _Server(folder)
    try:
        yield folder, server
    finally:
        server.stop()


@pytest.fixture
def http_root(http_server):
    """As :func:`http_server`; yields (folder, base URL)."""
    folder, server = http_server
    yield folder, server.base
