"""The site's pages and the inputs besides the store it is rendered from, without the drawing.

:func:`site_inputs` is what a site's stamp records of its pages, templates, catalog and settings;
``sitegen check`` recomputes it for every check. It lives apart from :mod:`sitegen.render.site`
so that a check does not import the renderer's matplotlib, trimesh and Neuroglancer (most of a
check's time); :mod:`sitegen.render.site` re-exports every name defined here.
"""

from __future__ import annotations

import contextlib
import dataclasses
import re
from pathlib import Path

from sitegen.errors import ConfigError

__all__ = ["PAGES", "REPO_ROOT", "SUBPAGES", "site_inputs", "site_pages", "navigation",
           "nav_problem"]

REPO_ROOT = Path(__file__).resolve().parents[2]
#: The pages of the site, in navigation order: (content file stem, page path, navigation label).
PAGES: tuple[tuple[str, str, str], ...] = (
    ("index", "index.html", "Overview"),
    ("methods", "methods.html", "Methods"),
    ("results", "results.html", "Results"),
    ("suite", "suite.html", "Wider suite"),
    ("figures", "figures.html", "Figures"),
    ("gallery", "gallery.html", "Gallery"),
)
#: Pages reached from another page rather than from the navigation: stem -> the stem of the page
#: they belong to, whose link the navigation marks while one of them is shown. The wider suite's
#: tables are one (they made the study's Results page a megabyte, 0.74 MB of it the suite), so that
#: Results holds the membrane measures and the navigation keeps five links, one line on a phone.
SUBPAGES: dict[str, str] = {"suite": "results"}
#: The name a project's own page may have (it becomes ``<name>.html`` at the site's root).
_PAGE_STEM = re.compile(r"^[a-z0-9][a-z0-9_-]*$")
#: Names a project's own page cannot take: the site's folders and files of those names.
_RESERVED_STEMS = ("crops", "gallery", "figures", "tables", "static", "vendor", "neuroglancer",
                   "sitegen-stamp")


def page_title(stem: str, meta: dict[str, str]) -> str:
    """A content page's name, in the navigation and as its heading: its front matter's title,
    else its file name in words ('lab-notes' -> 'Lab Notes')."""
    return meta.get("title") or stem.replace("-", " ").title()


def site_pages(config) -> tuple[tuple[str, str, str], ...]:
    """The site's pages in navigation order, as (stem, file, label): :data:`PAGES`, then each page
    of the project's own ``content/pages/`` that is not one of them, by name, labelled by its
    front-matter title (as MkDocs adds a page it finds). A name that could not be a page (see
    :func:`sitegen.render.site.page_warnings`) is left out."""
    known = {stem for stem, _, _ in PAGES}
    extra = []
    own = config.root / "content" / "pages"
    if own.is_dir() and own.resolve() != (REPO_ROOT / "content" / "pages").resolve():
        for path in sorted(own.glob("*.md")):
            stem = path.stem
            if stem in known or not _PAGE_STEM.match(stem) or stem in _RESERVED_STEMS:
                continue
            try:
                label = page_title(stem, _split_front_matter(_read_page(path), path)[0])
            except ConfigError:
                # kept: rendering it then raises the page's own error (file and line)
                label = page_title(stem, {})
            extra.append((stem, f"{stem}.html", label))
    return PAGES + tuple(extra)


def navigation(config, pages: tuple[tuple[str, str, str], ...]
               ) -> tuple[list[tuple[str, str, str]], dict[str, str]]:
    """(the pages the navigation lists, in its order; the sub-pages, stem -> the stem of the
    page the navigation marks for them) for the site's ``pages`` (:func:`site_pages`).

    Without ``[site] nav``: every page but the sub-pages of :data:`SUBPAGES`, in site order.
    With it: the pages it names, in its order (:func:`nav_problem` has checked that each is a
    page); a sub-page it names is listed as a page of its own, one it leaves out stays a
    sub-page."""
    listed = tuple(config.site.nav)
    if not listed:
        return [p for p in pages if p[0] not in SUBPAGES], dict(SUBPAGES)
    by_stem = {p[0]: p for p in pages}
    return ([by_stem[stem] for stem in listed if stem in by_stem],
            {stem: parent for stem, parent in SUBPAGES.items() if stem not in listed})


def nav_problem(config) -> str | None:
    """What is wrong with ``[site] nav`` for this project's pages (a name that is no page of
    the site), or None. Checked before a build's analysis, so that a typo costs no crop."""
    stems = [stem for stem, _, _ in site_pages(config)]
    unknown = [stem for stem in config.site.nav if stem not in stems]
    if not unknown:
        return None
    import difflib

    def hint(stem: str) -> str:
        close = difflib.get_close_matches(stem, stems, n=1)
        return f" (did you mean {close[0]!r}?)" if close else ""

    # Every name that is no page, at once, as the configuration's own mistakes are named.
    what = (f"{unknown[0]!r} is not a page of this site{hint(unknown[0])}" if len(unknown) == 1
            else f"{', '.join(f'{s!r}{hint(s)}' for s in unknown)} are not pages of this site")
    return (f"{config.source or 'sitegen.toml'}: [site] nav: {what}; its pages are "
            f"{', '.join(stems)} (content/pages/<name>.md)")


def _search_dirs(config, *parts: str) -> list[Path]:
    """The project's folder first, the sitegen checkout's as the default (Pelican-style override)."""
    dirs = [config.root.joinpath(*parts), REPO_ROOT.joinpath(*parts)]
    out: list[Path] = []
    for d in dirs:
        if d.is_dir() and d.resolve() not in [o.resolve() for o in out]:
            out.append(d)
    return out


def site_inputs(config) -> dict[str, str]:
    """SHA-256 of everything besides the store that a site is rendered from: each page as found
    (a project's own or sitegen's), every template and static file by the path it is used under
    (a project's overriding sitegen's), the catalog, and the ``[site]``, ``[data]``,
    ``[analysis]`` and ``[suite]`` settings (Methods quotes the parameters; a render records those
    it quotes, the store's, see :func:`sitegen.render.quantities.quoted_config`).
    The site's stamp records it, so that ``sitegen check`` finds a site stale after an edit of
    any of them, as after a change of the store."""
    import hashlib
    import json

    def digest(data: bytes) -> str:
        return hashlib.sha256(data).hexdigest()

    out: dict[str, str] = {}
    for stem, _, _ in site_pages(config):
        with contextlib.suppress(ConfigError):
            out[f"pages/{stem}.md"] = digest(_find_page(config, stem).read_bytes())
    for folder in reversed(_search_dirs(config, "templates")):
        for path in sorted(folder.rglob("*")):
            if path.is_file() and "__pycache__" not in path.parts:
                out[f"templates/{path.relative_to(folder).as_posix()}"] = digest(path.read_bytes())
    catalog = config.path("catalog")
    if catalog.is_file():
        out["catalog"] = digest(catalog.read_bytes())
    for section in ("site", "data", "analysis", "suite"):
        value = dataclasses.asdict(getattr(config, section))
        out[f"sitegen.toml [{section}]"] = digest(json.dumps(value, sort_keys=True,
                                                            default=str).encode())
    return dict(sorted(out.items()))


def _read_page(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (byte {exc.start}); save the page as "
                          "UTF-8") from None


def _find_page(config, stem: str) -> Path:
    for folder in _search_dirs(config, "content", "pages"):
        path = folder / f"{stem}.md"
        if path.is_file():
            return path
    # Every folder tried, whether or not it exists: a sitegen installed away from its checkout
    # (a non-editable pip install) has no content/pages/ beside it, and that is the news.
    from sitegen.render.quantities import and_list

    tried = [config.root / "content" / "pages", REPO_ROOT / "content" / "pages"]
    if tried[0].resolve() == tried[1].resolve():
        tried = tried[:1]
    looked = and_list([str(folder) + ("" if folder.is_dir() else " (no such folder)")
                       for folder in tried])
    raise ConfigError(f"content page {stem}.md not found (looked in {looked}); sitegen runs "
                      "from its checkout, whose content/pages/ holds its own pages (install it "
                      "with `pip install -e` from there)")


def _split_front_matter(text: str, source: Path | None = None) -> tuple[dict[str, str], str]:
    meta: dict[str, str] = {}
    lines = text.splitlines(keepends=True)
    if lines and lines[0].rstrip("\n") == "---":
        close = next((i for i in range(1, len(lines)) if lines[i].rstrip("\n") == "---"), None)
        if close is None:
            # Without its closing line the whole page would be read as front matter, silently.
            raise ConfigError(f"{source or 'a content page'}:1: front matter opened by '---' is "
                              "never closed (a line '---' after it)")
        for line in lines[1:close]:   # none at all is an empty front matter, as in MkDocs
            if ":" in line:
                k, v = line.split(":", 1)
                meta[k.strip()] = v.strip()
        return meta, "".join(lines[close + 1:])
    return meta, text
