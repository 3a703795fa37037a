"""What a build keeps of a remote crop (``http(s)://``, ``s3://``) to tell whether its data changed.

A local crop's files are listed and hashed (:func:`sitegen.io.data_record`); a remote one cannot
be listed (an HTTP server or object store need not list folders), and fetching every chunk on
each build would cost what reading the crop costs. Its record is a hash of its *metadata
documents* instead, byte for byte as the server sends them: the crop group's, and for each
class the build reads, the class group's and its level array's (shape, chunks, codecs and
attributes). A CellMap array's attributes count its voxels of each label
(``cellmap.annotation.complement_counts``), so a re-exported annotation moves them; an edit of
chunks alone, behind documents left as they were, is not seen (README).

This module is apart from :mod:`sitegen.io` on purpose: the reader's source is part of every
crop's code version (:func:`sitegen.freshness.code_version`), and how a build *compares* remote data
does not change how a crop is *read*.
"""

from __future__ import annotations

import hashlib
from typing import Any, Mapping, Sequence
from urllib.parse import urlparse

from .io import _UNREADABLE, local_path

__all__ = ["REMOTE_ERRORS", "EM_ARRAYS", "em_array", "is_remote", "metadata_record", "metadata_digest", "server_of",
           "connection_failure", "unreachable_servers"]


def _remote_errors() -> tuple[type[BaseException], ...]:
    errors = list(_UNREADABLE)
    try:
        import botocore.exceptions

        # An S3 endpoint out of reach, or its refusal: s3fs passes botocore's errors on.
        errors += [botocore.exceptions.BotoCoreError, botocore.exceptions.ClientError]
    except ImportError:  # only the S3 reader brings it
        pass
    return tuple(errors)


#: What fetching a remote crop's documents raises when its server cannot answer: no server, a
#: connection refused or timed out, an HTTP error other than 404, an S3 endpoint out of reach.
REMOTE_ERRORS = _remote_errors()

#: The metadata documents hashed, by zarr format: the crop group's, each class group's
#: (``{class}``) and its level array's (``{class}/{scale}``). zarr v2 also keeps consolidated
#: metadata at the crop group, which a reader may use in place of the others.
_DOCUMENTS = {
    3: (("zarr.json",), ("{class}/zarr.json",), ("{class}/{scale}/zarr.json",)),
    2: ((".zgroup", ".zattrs", ".zmetadata"), ("{class}/.zgroup", "{class}/.zattrs"),
        ("{class}/{scale}/.zarray", "{class}/{scale}/.zattrs")),
}


def is_remote(url: str) -> bool:
    """Whether ``url`` names a crop on a server (anything but a local path or ``file://``)."""
    return local_path(url) is None


def _options(url: str, storage_options: Mapping[str, Any] | None,
             timeout_s: float) -> dict[str, Any]:
    """fsspec options as :func:`sitegen.io.open_crop` reads with: the caller's, read timeouts,
    and anonymous S3 access (the public bucket) unless the caller says otherwise."""
    scheme = urlparse(url).scheme.lower()
    options = dict(storage_options or {})
    if scheme in ("http", "https") and "client_kwargs" not in options:
        import aiohttp

        options["client_kwargs"] = {"timeout": aiohttp.ClientTimeout(
            total=None, sock_connect=timeout_s, sock_read=timeout_s)}
    elif scheme == "s3":
        if "config_kwargs" not in options:
            options["config_kwargs"] = {"connect_timeout": timeout_s, "read_timeout": timeout_s}
        options.setdefault("anon", True)
    return options


def _absent(answer: Any) -> bool:
    """Whether a server's answer to one document says it has none: a 404, or a 403, which a
    bucket that does not let anonymous readers list it sends for a key it does not hold. (A
    403 for every document, credentials gone, then reads as a crop whose documents all went:
    a change, and the crop's read says why.)"""
    if isinstance(answer, (FileNotFoundError, PermissionError)):
        return True
    return getattr(answer, "status", None) in (403, 404) and isinstance(answer, BaseException)


def metadata_digest(url: str, classes: Sequence[str], scale: str, *,
                    storage_options: Mapping[str, Any] | None = None,
                    timeout_s: float = 60.0) -> str | None:
    """A hash of a remote crop's metadata documents (see the module's docstring). A document
    the server does not have (404, or 403 from a bucket that hides what it lacks) is hashed as
    absent, so a class added or removed counts as a change; None when it has none of them (no
    crop at that address). Paths are relative to the crop group, so a mirror elsewhere has the
    same digest.

    Each format's documents are asked for at once, zarr v3's first (one, the crop group's;
    where it has none, v2's). Raises one of :data:`REMOTE_ERRORS` when the server answers
    anything but a document, a 404 or a 403 (see :func:`_absent`).
    """
    import fsspec

    fs, root = fsspec.core.url_to_fs(url, **_options(url, storage_options, timeout_s))
    root = root.rstrip("/")

    def fetch(names: list[str]) -> dict[str, bytes | None]:
        got = fs.cat([f"{root}/{n}" for n in names], on_error="return")
        out: dict[str, bytes | None] = {}
        for name in names:
            value = got.get(f"{root}/{name}", FileNotFoundError(name))
            if _absent(value):
                out[name] = None
            elif isinstance(value, BaseException):
                raise value
            else:
                out[name] = bytes(value)
        return out

    documents = fetch(list(_DOCUMENTS[3][0]))
    fmt = 3 if documents["zarr.json"] is not None else 2
    top, groups, arrays = _DOCUMENTS[fmt]
    names = [] if fmt == 3 else list(top)
    names += [n.format(**{"class": c, "scale": scale}) for c in classes for n in (*groups, *arrays)]
    documents.update(fetch(names))
    if all(body is None for body in documents.values()):
        return None
    h = hashlib.sha256()
    for name in sorted(documents):
        body = documents[name]
        h.update(f"{name}\0".encode())
        h.update(b"absent" if body is None else hashlib.sha256(body).digest())
    return h.hexdigest()[:32]


def metadata_record(url: str, classes: Sequence[str], scale: str, *,
                    storage_options: Mapping[str, Any] | None = None,
                    timeout_s: float = 60.0) -> dict[str, str] | None:
    """The record a build keeps of a remote crop's data: ``{"metadata": metadata_digest}``; None
    when the server holds none of its documents (the crop is not at that address: moved, or a
    path mistyped), which a build treats as a local crop not where the catalog says."""
    digest = metadata_digest(url, classes, scale, storage_options=storage_options,
                             timeout_s=timeout_s)
    return None if digest is None else {"metadata": digest}


#: The EM volumes a CellMap dataset may hold (SPEC section 4), in the order they are looked for.
EM_ARRAYS = ("fibsem-uint8", "fibsem-uint16", "fibsem-int16")
_GROUP_DOCUMENTS = ("zarr.json", ".zattrs", ".zgroup")


def em_array(url: str, *, storage_options: Mapping[str, Any] | None = None,
             timeout_s: float = 60.0) -> str | None:
    """The EM volume beside a CellMap crop, as its Neuroglancer link names it: for a crop group
    ``<dataset>.zarr/recon-1/labels/groundtruth/<crop>``, the first of ``recon-1/em/`` +
    :data:`EM_ARRAYS` whose group the server holds (``zarr.json``, or v2's ``.zattrs`` or
    ``.zgroup``), e.g. ``"recon-1/em/fibsem-uint16"``; ``""`` when it holds none of them, and
    None for a URL not in that layout. The documents are asked for at once. Raises one of
    :data:`REMOTE_ERRORS` when the server answers anything but a document, a 404 or a 403."""
    import fsspec

    base, marker = url.rstrip("/"), "/labels/groundtruth/"
    if marker not in base:
        return None
    recon = base[:base.index(marker)]               # .../<dataset>.zarr/recon-1
    fs, root = fsspec.core.url_to_fs(recon, **_options(recon, storage_options, timeout_s))
    root = root.rstrip("/")
    paths = {(name, doc): f"{root}/em/{name}/{doc}" for name in EM_ARRAYS for doc in _GROUP_DOCUMENTS}
    got = fs.cat(list(paths.values()), on_error="return")
    for name in EM_ARRAYS:
        for doc in _GROUP_DOCUMENTS:
            value = got.get(paths[name, doc], FileNotFoundError(doc))
            if not isinstance(value, BaseException):
                return f"{recon.rsplit('/', 1)[-1]}/em/{name}"
            if not _absent(value):
                raise value
    return ""


def server_of(url: str) -> str:
    """The server a remote crop is read from, as its URL names it: ``https://host:port`` or
    ``s3://bucket``; the crops of one server share its reachability."""
    parts = urlparse(url)
    return f"{parts.scheme.lower()}://{parts.netloc}"


def connection_failure(exc: BaseException) -> bool:
    """Whether ``exc`` says the server itself could not be reached (no such host, a connection
    refused, reset or timed out), rather than that it answered with an error for one document:
    the former holds for every crop of that server, the latter may be one crop's own."""
    if isinstance(exc, (TimeoutError, ConnectionError)):
        return True
    try:
        import aiohttp

        if isinstance(exc, aiohttp.ClientConnectionError):
            return True
    except ImportError:  # pragma: no cover - fsspec's HTTP reader brings it
        pass
    try:
        import botocore.exceptions

        # ConnectionError: EndpointConnectionError (refused, no such host), ConnectTimeoutError,
        # ProxyConnectionError; HTTPClientError: ReadTimeoutError, ConnectionClosedError. The
        # two are separate branches of botocore's tree (an endpoint nobody answers raises the
        # first, and was once taken for a server that answered).
        if isinstance(exc, (botocore.exceptions.ConnectionError,
                            botocore.exceptions.HTTPClientError)):
            return True
    except ImportError:  # only the S3 reader brings it
        pass
    return False


def unreachable_servers(urls: Sequence[str], classes: Sequence[str], scale: str, *,
                        storage_options: Mapping[str, Any] | None = None,
                        timeout_s: float = 60.0) -> dict[str, tuple[str, BaseException]]:
    """The servers among those of ``urls`` that cannot be reached, each with the URL it was
    tried with and the error. One crop's metadata (its first URL) is asked of each server, the
    servers side by side, and where that fails to connect, a second crop's (a server may stall
    on one path alone); a server that answers anything, an error for that crop included, is
    reachable. A build does not read the other crops of a server that is not: each would wait
    out the read timeout again (twice or more per crop), offline, for nothing.
    ``storage_options`` are fsspec's, as :func:`metadata_digest` takes them."""
    from concurrent.futures import ThreadPoolExecutor

    by_server: dict[str, list[str]] = {}
    for url in urls:
        tried = by_server.setdefault(server_of(url), [])
        if len(tried) < 2 and url not in tried:
            tried.append(url)

    def probe(server: str) -> tuple[str, BaseException] | None:
        failure = None
        for url in by_server[server]:
            try:
                metadata_digest(url, classes, scale, storage_options=storage_options,
                                timeout_s=timeout_s)
            except REMOTE_ERRORS as exc:
                if not connection_failure(exc):
                    return None
                failure = failure or (url, exc)
                continue
            return None
        return failure

    if not by_server:
        return {}
    with ThreadPoolExecutor(max_workers=min(8, len(by_server))) as pool:
        answers = dict(zip(by_server, pool.map(probe, by_server)))
    return {server: answer for server, answer in answers.items() if answer is not None}
