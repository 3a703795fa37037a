"""Shared fixtures: loopback servers standing in for the CellMap bucket.

Nothing here talks to anything but 127.0.0.1.
"""

from __future__ import annotations

import functools
import http.server
import os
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


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    """Files only, as the bucket serves them over HTTPS: a folder's URL is 404, not a listing
    (an object store lists nothing over plain HTTP; a reader that needs a listing fails there)."""

    def log_message(self, format, *args):  # noqa: A002 - the base class's name
        pass

    def list_directory(self, path):
        self.send_error(404, "no listing")
        return None


@pytest.fixture
def http_root(tmp_path):
    """Serve ``tmp_path / 'bucket'`` over HTTP on 127.0.0.1, files only (no folder listing);
    yields (folder, base URL)."""
    folder = tmp_path / "bucket"
    folder.mkdir()
    handler = functools.partial(_QuietHandler, directory=str(folder))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield folder, f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=5)
