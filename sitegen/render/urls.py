"""Page-relative links: the one function every href and src of the site goes through.

The site is opened from ``file://``, from ``sitegen serve`` and from a GitHub Pages sub-path
(``/<repo>/``). Only a link relative to the page that holds it works in all three, so no page
ever writes an absolute path. Paths here are site paths: POSIX, relative to the site root, no
leading slash (``crops/crop1.html``, ``vendor/model-viewer.min.js``).
"""

from __future__ import annotations

import os
import posixpath
from urllib.parse import urlsplit

#: The environment variable that holds the published site's address (e.g.
#: ``https://<user>.github.io/<repo>/``): the site's Neuroglancer links name their meshes by it,
#: and the paper's numbers.tex quotes it (``\SitegenSiteUrl``).
SITE_URL_ENV = "SITEGEN_SITE_URL"

__all__ = ["SITE_URL_ENV", "is_web_address", "relative_url", "site_path", "site_url_from_env"]


def is_web_address(value: str) -> bool:
    """Whether ``value`` is an http(s) address with a host (and, if any, a valid port)."""
    try:
        parts = urlsplit(value)
        _ = parts.port   # raises for a port out of range or not a number
        return parts.scheme in ("http", "https") and bool(parts.hostname)
    except ValueError:   # "https://[lab.org/": an unclosed IPv6 bracket, a bad port
        return False


def site_url_from_env() -> str | None:
    """The published site's address from :data:`SITE_URL_ENV`, or None when it is unset or empty.

    Raises
    ------
    ConfigError
        If it is not an http(s) address with a host: "user.github.io/repo/" or "http://" would
        otherwise give the Neuroglancer links a broken mesh source and the paper no address,
        silently.
    """
    from sitegen.errors import ConfigError

    value = os.environ.get(SITE_URL_ENV, "").strip()
    if not value:
        return None
    if not is_web_address(value):
        raise ConfigError(f"{SITE_URL_ENV} = {value!r}: not the address of a site; give it in "
                          "full, as http(s)://host/path/ (e.g. https://<user>.github.io/<repo>/), "
                          "or unset it")
    return value


def site_path(*parts: str) -> str:
    """Join ``parts`` into a normalised site path, refusing anything that leaves the site.

    >>> site_path("crops", "crop1.html")
    'crops/crop1.html'
    """
    joined = posixpath.normpath(posixpath.join(*parts)) if parts else "."
    if joined.startswith("/") or joined == ".." or joined.startswith("../"):
        raise ValueError(f"Invalid site path {joined!r}: it must stay inside the site root")
    return joined


def relative_url(from_page: str, to_path: str) -> str:
    """The link from the page ``from_page`` to ``to_path``, both site paths.

    Parameters
    ----------
    from_page : str
        The page holding the link, e.g. ``crops/crop1.html`` (a file: its folder is the base).
    to_path : str
        The target, e.g. ``index.html``, ``figures/strip.svg`` or ``crops/`` (a trailing slash
        marks a folder and is kept). A fragment (``#...``) is kept as it is.

    Returns
    -------
    str
        A relative URL: ``../index.html`` from ``crops/crop1.html``; ``crop2.html`` between two
        crop pages; ``./`` for the site root seen from a top-level page.

    >>> relative_url("crops/crop1.html", "index.html")
    '../index.html'
    """
    target, hash_mark, fragment = to_path.partition("#")
    base = posixpath.dirname(site_path(from_page))
    if target == "":
        # A pure fragment refers to the page itself.
        return f"#{fragment}" if hash_mark else posixpath.basename(from_page)
    is_folder = target.endswith("/") or target in (".", "./")
    rel = posixpath.relpath(site_path(target), base or ".")
    if is_folder:
        rel = "./" if rel == "." else rel + "/"
    return rel + (hash_mark + fragment if hash_mark else "")
