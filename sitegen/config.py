"""``sitegen.toml``: the project's configuration, validated once into frozen dataclasses.

The file has six tables; every key is optional and its default lives on the schema below::

    [paths]      # relative paths are relative to the folder holding the configuration file
    catalog = "content/crops_demo.csv"
    results = "results"
    site = "site"
    paper = "paper/generated"
    phantom_cache = ".cache/phantoms"

    [data]
    ecs_classes = ["ecs"]     # the study counted basement membrane as ECS: ["ecs", "bm"]
    scale = "s0"

    [analysis]   # every field of sitegen.analysis.params.Params, SPEC defaults
    working_voxel_nm = 16.0

    [suite]      # every field of sitegen.analysis.suite.SuiteParams (SPEC section 2's wider suite)
    matched_voxel_nm = 8.0

    [site]
    title = "..."

    [paper]
    macro_prefix = ""        # letters before every number macro of numbers(-suite).tex

An unknown table or key, or a value of the wrong type or range, is one :class:`ConfigError` that
names the file and the key (``sitegen.toml: analysis.surface_sigma_vox must be a finite number > 0,
got -1``).
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import shlex
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Literal, get_args, get_origin, get_type_hints

from .analysis.params import Params
from .analysis.suite import SuiteParams
from .errors import ConfigError

__all__ = ["Config", "PathsConfig", "DataConfig", "SiteConfig", "load_config", "DEFAULT_CONFIG_NAME"]

DEFAULT_CONFIG_NAME = "sitegen.toml"


def _doc(text: str, **kw: Any) -> Any:
    return field(metadata={"doc": text}, **kw)


@dataclass(frozen=True)
class PathsConfig:
    """Where things are. Relative paths are resolved against the configuration file's folder."""

    catalog: Path = _doc("The crop catalog (CSV, see sitegen.catalog).",
                         default=Path("content/crops_demo.csv"))
    results: Path = _doc("The results store: the one source of every published number.",
                         default=Path("results"))
    site: Path = _doc("Where the built web companion is written.", default=Path("site"))
    paper: Path = _doc("Where `sitegen paper` writes LaTeX tables and number macros.",
                       default=Path("paper/generated"))
    phantom_cache: Path = _doc("Where phantom crops of the catalog are generated on first use.",
                               default=Path(".cache/phantoms"))
    render_cache: Path = _doc("Where drawn images (posters, histograms) are kept by the hash of "
                              "what they are drawn from, so a re-render redraws only what "
                              "changed.", default=Path(".cache/render"))


@dataclass(frozen=True)
class DataConfig:
    """How crops are read."""

    ecs_classes: tuple[str, ...] = _doc(
        "Label classes whose union is the ECS mask. Each listed class that a crop has is used; a "
        "crop with none of them is an error. The study counted basement membrane as ECS: "
        "['ecs', 'bm'].",
        default=("ecs",),
    )
    scale: str = _doc("Multiscale level read (s0 = native resolution).", default="s0")
    read_timeout_s: float = _doc(
        "Seconds a remote read (HTTP or S3) may wait for the server before the crop fails; it "
        "does not enter the results.",
        default=60.0,
    )

    def __post_init__(self) -> None:
        if not (self.read_timeout_s > 0 and math.isfinite(self.read_timeout_s)):
            raise ValueError(f"read_timeout_s must be a finite number > 0, got {self.read_timeout_s!r}")
        if not self.ecs_classes:
            raise ValueError("ecs_classes: must name at least one label class")
        if any(not c for c in self.ecs_classes):
            raise ValueError("ecs_classes: class names must be non-empty")
        if "cell" in self.ecs_classes:
            # The cells' own labels as ECS: every cell voxel would be ECS too.
            raise ValueError("ecs_classes: 'cell' is the crop's cell instance labels, not an "
                             "ECS class (the study's are 'ecs' and 'bm')")
        odd = [c for c in self.ecs_classes if "/" in c or "\\" in c or c in (".", "..")]
        if odd:
            raise ValueError(f"ecs_classes: {', '.join(map(repr, odd))}: a class is a group "
                             "of the crop, named without a path")


@dataclass(frozen=True)
class SiteConfig:
    """What the web companion says about itself."""

    title: str = _doc(
        "Title of the companion site.",
        default="Extracellular-space preservation: Chemical fixation vs Rapid HPF",
    )
    description: str = _doc(
        "One sentence under the title.",
        default="Membrane topology of FIB-SEM crops: curvature, protrusion and contact gap.",
    )
    crops_note: str = _doc(
        "Markdown said on the Overview after the count of crops: where the catalog's crops come "
        "from, and which crops of their source it leaves out, and why (the study's manifest lists "
        "60 crops, of which its published results hold 55). Empty: nothing is said.",
        default="",
    )
    published_url: str = _doc(
        "Where the values a store imports were published (an http(s) address, e.g. the study's "
        "results repository): the provenance note of Overview and Methods links the imported "
        "per-crop table to it, so that a reader can trace its numbers. Empty: no link.",
        default="",
    )
    repo_url: str = _doc(
        "The source code's repository (an http(s) address): every page's footer links to it, "
        "as MkDocs' repo_url, beside the sitegen version and analysis code that computed the "
        "numbers. Empty: no link.",
        default="",
    )
    nav: tuple[str, ...] = _doc(
        "The navigation's pages, in order, by their names (the Markdown file's name without "
        ".md: index, methods, results, suite, figures, gallery, and a project's own), as "
        "MkDocs' nav. A page left out is still written and linked from the others, but not "
        "listed; the wider suite listed is a page of its own, left out it stays under Results. "
        "Empty: sitegen's order, then a project's own pages by name.",
        default=(),
    )

    def __post_init__(self) -> None:
        from sitegen.render.urls import is_web_address

        seen: set[str] = set()
        for name in self.nav:
            if name.endswith(".md") and re.fullmatch(r"[a-z0-9][a-z0-9_-]*", name[:-3]):
                raise ValueError(f"nav: {name!r} names a page by its file; write "
                                 f"{name[:-3]!r}, the page's name (without .md)")
            if not re.fullmatch(r"[a-z0-9][a-z0-9_-]*", name):
                raise ValueError(f"nav: {name!r} is not a page's name (the file name of "
                                 "content/pages/<name>.md, e.g. 'results')")
            if name in seen:
                raise ValueError(f"nav: {name!r} is listed twice")
            seen.add(name)

        for key in ("published_url", "repo_url"):
            value = getattr(self, key)
            if value.strip() and not is_web_address(value.strip()):
                raise ValueError(f"{key} must be an http(s) address with a host, got {value!r}")


@dataclass(frozen=True)
class PaperConfig:
    """How the paper's generated files name their numbers."""

    macro_prefix: str = _doc(
        "Letters put before the name of every number macro of numbers.tex and "
        "numbers-suite.tex ('Supp' gives \\SuppNCrops and "
        "\\SuppSuiteNativeEcsFractionLiverHPFMedian), so that a second generated set, say a run with other parameters for a supplement, can "
        "be input beside the first in one manuscript. A prefixed numbers.tex holds only its "
        "number macros and its own \\if<prefix>SitegenSuiteNumbers: the methods section and its "
        "switches belong to the unprefixed set.",
        default="",
    )

    def __post_init__(self) -> None:
        if not re.fullmatch(r"[A-Za-z]*", self.macro_prefix):
            raise ValueError(f"macro_prefix must be letters only (a TeX macro name), got "
                             f"{self.macro_prefix!r}")


def _example(names) -> str:
    """The name to show of a folder's files: the first in order, a hidden one (a lock or a
    temporary file) only when there is no other."""
    return min(names, key=lambda n: (n.startswith("."), n))


@dataclass(frozen=True)
class Config:
    """The whole, validated configuration. ``root`` is the folder relative paths start from."""

    root: Path
    source: Path | None
    paths: PathsConfig
    data: DataConfig
    analysis: Params
    site: SiteConfig
    suite: SuiteParams = field(default_factory=SuiteParams)
    paper: PaperConfig = field(default_factory=PaperConfig)
    #: The ``[paths]`` keys the configuration file or the command line set (the others are
    #: defaults), so that an error about a default path can say it is one.
    paths_given: frozenset[str] = frozenset()
    #: The paths given on the command line (``--site``, ...): errors name them so.
    paths_overridden: frozenset[str] = frozenset()

    def path(self, name: str) -> Path:
        """The absolute path of ``[paths] name``."""
        # Resolved when absolute too: "/p/sub/../results" is the store, and the clash checks
        # compare resolved paths.
        return (self.root / getattr(self.paths, name)).resolve()

    def output_problem(self) -> str | None:
        """Why the site or paper folder may not be written as configured, or None.

        The site folder is replaced as a whole, so it must not be, or hold, the results store,
        the catalog, the configuration, the project folder, the phantom cache or the render
        cache, and an existing
        folder must be a site sitegen wrote (its ``sitegen-stamp.json``) or empty; the paper's
        generated folder must not be the store either. Checked before any analysis.
        """
        from .render.stamp import STAMP_FILE

        site = self.path("site")
        # paths_problem ends with results_problem; paper_problem adds the paper folder's contents.
        problem = (self.paths_problem() or self.paper_problem() or self.cache_problem()
                   or self.unwritable("results", "site"))
        if problem is not None:
            return problem
        if site.exists():
            if not site.is_dir():
                return f"{self.named('site')}: it is a file, not a folder"
            # What a fresh clone's site/ holds (its README), or what a build wrote (the stamp).
            others = {p.name for p in site.iterdir()} - {"README.md", ".nojekyll"}
            if others and not (site / STAMP_FILE).is_file():
                return (f"{self.named('site')}: the folder holds files sitegen did not write (no "
                        f"{STAMP_FILE}, e.g. {_example(others)!r}), and a build replaces the "
                        "whole folder; choose an empty or new folder, or remove it yourself")
            from .render.stamp import KEPT_IN_SITE, added_outputs, read_stamp

            added = added_outputs(read_stamp(site) or {}, site, keep=KEPT_IN_SITE)
            if added:
                # Files put into a built site by hand: the swap of the whole folder would
                # delete them without a word.
                return (f"{self.named('site')}: the folder holds {len(added)} file(s) its last "
                        f"build did not write (e.g. {added[0]!r}), and a build replaces the whole "
                        "folder; move them out (a file the site should carry goes in the "
                        "project's templates/static/), or delete them")
        return None

    def paths_problem(self) -> str | None:
        """Why the store, site and paper folders cannot be this project's as configured, or
        None: the store is a file, or the site or the paper folder is, holds or lies in another
        of its folders. The part of :meth:`output_problem` that ``sitegen check`` shares: what it
        compares would otherwise be one folder taken for another."""
        return (self._own_folder_problem(
                    "site", ("results", "catalog", "phantom_cache", "render_cache", "project",
                             "configuration"),
                    lead="the site folder is replaced as a whole on every build, and ")
                or self._own_folder_problem("paper", self._PAPER_CLASHES)
                or self.results_problem())

    #: What the paper's generated folder may not be, hold or lie in.
    _PAPER_CLASHES = ("results", "site", "catalog", "project", "configuration")

    def _own_folder_problem(self, name: str, others: tuple[str, ...], *, lead: str = "",
                            advice: str = "choose a folder of its own") -> str | None:
        """Why the folder ``name`` cannot be its own, or None: it is, holds or lies in one of
        the ``others`` (:meth:`_clash`), or lies in the store."""
        folder = self.path(name)
        clash = self._clash(folder, *others)
        if clash is not None:
            verb, what, path, other = clash
            # The other path as it was given: "--results /p/site" where the command line moved
            # the store onto the site, so that the message names what the user typed too.
            given = self.named(other) if other in self.paths_overridden else str(path)
            return f"{self.named(name)}: {lead}it {verb} {what} ({given}); {advice}"
        inside = self._inside_store(folder)
        return None if inside is None else f"{self.named(name)}: {inside}"

    def unwritable(self, *names: str) -> str | None:
        """Why one of the folders ``names`` cannot be written, or None: the folder, or the
        nearest folder above it that exists (where it would be made), is on a read-only file
        system or not writable by this user. Asked before any work: a paper folder found
        read-only after the analysis failed the build with the site already replaced."""
        for name in names:
            there = self.path(name)
            while not there.exists() and there != there.parent:
                there = there.parent
            if os.access(there, os.W_OK):
                continue
            try:
                read_only = bool(os.statvfs(there).f_flag & os.ST_RDONLY)
            except OSError:
                read_only = False
            what = "it" if there == self.path(name) else f"{there}, where it would be made,"
            why = (f"{what} is on a read-only file system" if read_only else
                   f"this user may not write {what.removesuffix(',')}")
            return f"{self.named(name)}: {why}; make it writable, or choose a folder that is"
        return None

    def cache_problem(self) -> str | None:
        """Why the render cache or the phantom cache may not be used as configured, or None:
        either must be a folder, or not yet exist (a file there failed each phantom crop with
        a FileExistsError, and left the render cache silently unused); the render cache must
        not be, or hold, the project folder, the store, the catalog, the site or the paper
        folder."""
        for name in ("phantom_cache", "render_cache"):
            folder = self.path(name)
            if folder.exists() and not folder.is_dir():
                return f"{self.named(name)}: it is a file, not a folder"
        return self._own_folder_problem("render_cache",
                                        ("project", "results", "catalog", "site", "paper"),
                                        advice="give the cache a folder of its own")

    #: How :meth:`_clash` names each protected path.
    _PROTECTED = {"results": "the results store", "catalog": "the catalog",
                  "phantom_cache": "the phantom cache", "render_cache": "the render cache",
                  "site": "the site", "paper": "the paper folder",
                  "project": "the project folder", "configuration": "the configuration"}

    def _clash(self, folder: Path, *names: str) -> tuple[str, str, Path, str] | None:
        """The first of the named paths that ``folder`` is or holds, as (verb, what, path,
        name)."""
        for name in names:
            if name == "project":
                path = self.root.resolve()
            elif name == "configuration":
                if self.source is None:
                    continue
                path = Path(self.source).resolve()
            else:
                path = self.path(name)
            if path == folder or folder in path.parents:
                return ("is" if path == folder else "holds"), self._PROTECTED[name], path, name
        return None

    def advice(self, lines: list[str]) -> list[str]:
        """The lines with their advice fitted to a configuration other than ``./sitegen.toml``:
        each suggested command gets its ``--config``, and a changed setting is named in that
        file, so that the advice, run as written, works on this project and not the one beside
        it."""
        if self.source is None:
            return lines
        source = Path(self.source).resolve()
        if source == (Path.cwd() / "sitegen.toml").resolve():
            return lines
        try:
            shown = source.relative_to(Path.cwd().resolve()).as_posix()
        except ValueError:
            shown = str(source)
        command = re.compile(r"`sitegen (build|paper|measure|serve)([^`]*)`")
        shown = shlex.quote(shown)   # to be run as written, in a folder whose name has a space
        return [command.sub(lambda m: f"`sitegen {m[1]}{m[2]} --config {shown}`",
                            line.replace("sitegen.toml [", f"{source.name} ["))
                for line in lines]

    def named(self, name: str) -> str:
        """How an error names path ``name``: as the command line gave it (``--site /x``), or as
        the configuration sets it (``[paths] site = /x``)."""
        if name in self.paths_overridden:
            return f"{self.set_by(name)} {self.path(name)}"
        return f"{self.set_by(name)} = {self.path(name)}"

    def set_by(self, name: str) -> str:
        """What set path ``name``: its option where the command line gave it (``--site``),
        else its key (``[paths] site``)."""
        if name in self.paths_overridden:
            return f"--{name.replace('_', '-')}"
        return f"[paths] {name}"

    def _inside_store(self, folder: Path) -> str | None:
        """Why an output folder (or the render cache) may not lie inside the results store, or
        None: its files would be hashed as the store's, so that each render would leave the
        other output stale and check could never pass."""
        results = self.path("results")
        if results in folder.parents:
            return (f"it lies inside the results store ({results}), whose every file the outputs' "
                    "stamps record, so each render would make the other output stale; choose a "
                    "folder outside it")
        return None

    def load_catalog(self):
        """The catalog of ``[paths] catalog`` (:func:`sitegen.catalog.load_catalog`); where that
        key is not set and the default is not there, the error says that it was the default."""
        from .catalog import load_catalog
        from .errors import CatalogError

        try:
            return load_catalog(self.path("catalog"))
        except CatalogError as exc:
            if "catalog" not in self.paths_given and not self.path("catalog").exists() \
                    and self.source is None:
                # No sitegen.toml at all: the command line adds what to do about the folder.
                raise CatalogError(f"{exc}; that is [paths] catalog's default (`sitegen new` "
                                   "starts a project with a catalog of its own)") from None
            if "catalog" not in self.paths_given and not self.path("catalog").exists():
                raise CatalogError(
                    f"{exc}; [paths] catalog is not set, so this is its default, the demo's "
                    f"catalog under {self.root}: set [paths] catalog in sitegen.toml, or pass "
                    "--catalog (`sitegen new` starts a project with a catalog of its own)") from None
            raise

    def results_problem(self) -> str | None:
        """Why the results store folder cannot be one, or None."""
        results = self.path("results")
        if results.exists() and not results.is_dir():
            return f"{self.named('results')}: it is a file, not a results store folder"
        return None

    def paper_problem(self) -> str | None:
        """Why the paper's generated folder may not be written as configured, or None.

        It must not be, or hold, the results store, the site, the catalog, the configuration or
        the project folder, and an existing folder must be one sitegen wrote (its stamp) or empty:
        ``sitegen paper`` rewrites its files.
        """
        from .render.stamp import STAMP_FILE

        paper = self.path("paper")
        problem = self._own_folder_problem("paper", self._PAPER_CLASHES) or self.unwritable("paper")
        if problem is not None:
            return problem
        if paper.exists():
            if not paper.is_dir():
                return f"{self.named('paper')}: it is a file, not a folder"
            # What sitegen writes there: an interrupted render leaves them without the stamp
            # (written last), and must not lock the folder.
            from .render.paper import (NUMBERS_FILE, QUANTITIES_FILE, SUITE_NUMBERS_FILE,
                                       TABLE_FILES)

            ours = {NUMBERS_FILE, SUITE_NUMBERS_FILE, QUANTITIES_FILE, *TABLE_FILES.values(),
                    "README.md"}
            others = {p.name for p in paper.iterdir()
                      if p.name not in ours and not p.name.startswith("wrapper.")}
            if others and not (paper / STAMP_FILE).is_file():
                return (f"{self.named('paper')}: the folder holds files sitegen did not write (no "
                        f"{STAMP_FILE}, e.g. {_example(others)!r}), and `sitegen paper` rewrites "
                        "its files; choose an empty or new folder")
        return None

    def with_paths(self, **overrides: Path | str | None) -> "Config":
        """A copy with some ``[paths]`` replaced (CLI overrides; None leaves a path as it is)."""
        given = {k: Path(v) for k, v in overrides.items() if v is not None}
        unknown = set(given) - {f.name for f in fields(PathsConfig)}
        if unknown:
            raise ConfigError(f"unknown path override(s): {', '.join(sorted(unknown))}")
        # Overrides come from the command line: relative to the current folder, not the config's.
        given = {k: v.resolve() for k, v in given.items()}
        return dataclasses.replace(self, paths=dataclasses.replace(self.paths, **given),
                                   paths_given=self.paths_given | set(given),
                                   paths_overridden=self.paths_overridden | set(given))


_SECTIONS = {"paths": PathsConfig, "data": DataConfig, "analysis": Params, "suite": SuiteParams,
             "site": SiteConfig, "paper": PaperConfig}


def _describe(tp: Any) -> str:
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is bool:
        return "true or false"
    if tp is str:
        return "a string"
    if tp is Path:
        return "a path (string)"
    if get_origin(tp) is tuple:
        return "a list of numbers" if get_args(tp)[0] is float else "a list of strings"
    if get_origin(tp) is Literal:
        choices = [repr(c) for c in get_args(tp)]
        return ", ".join(choices[:-1]) + " or " + choices[-1] if len(choices) > 1 else choices[0]
    return str(tp)


def _coerce(tp: Any, value: Any) -> Any:
    """Check ``value`` (parsed TOML) against field type ``tp``; return it converted, or raise."""
    for number in (value if isinstance(value, list) else [value]):
        if isinstance(number, int) and not isinstance(number, bool) and \
                not -2**63 <= number < 2**63:
            # TOML's integers are 64-bit; Python's parser reads any length, and float() of a
            # 400-digit one would fail as an OverflowError, not as the value's mistake.
            raise TypeError(f"must be {_describe(tp)}, got an integer of "
                            f"{len(str(abs(number)))} digits, beyond TOML's 64 bits")
    if tp is bool:
        if isinstance(value, bool):
            return value
    elif tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif tp is str:
        if isinstance(value, str):
            return value
    elif get_origin(tp) is Literal:
        # A choice of words: a value of another type is told the choices, not "a string".
        if isinstance(value, str):
            return value   # the dataclass's own check names a word it does not know
    elif tp is Path:
        if isinstance(value, str) and value:
            return Path(value)
    elif get_origin(tp) is tuple and get_args(tp)[0] is str:
        if isinstance(value, list) and all(isinstance(v, str) for v in value):
            return tuple(value)
    elif get_origin(tp) is tuple and get_args(tp)[0] is float:
        if isinstance(value, list) and value and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            return tuple(float(v) for v in value)
        if isinstance(value, list) and not value:
            # [] is a list of numbers: what it lacks is one.
            raise TypeError("must list at least one number, got []")
    raise TypeError(f"must be {_describe(tp)}, got {_as_toml(value)}")


def _as_toml(value: Any) -> str:
    """A parsed TOML value as the file writes it (true, not Python's True), for a message."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return "[" + ", ".join(_as_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "a table"
    return repr(value) if not isinstance(value, str) else '"' + value.replace('"', '\\"') + '"'


def _did_you_mean(key: str, known, shown: str = "{}") -> str:
    """"; did you mean 'title'?" where ``key`` is a slip of one of ``known`` ('titel'), else
    ''; ``shown`` writes the match ('[{}]' for a table)."""
    import difflib

    close = difflib.get_close_matches(key, list(known), n=1, cutoff=0.75)
    return f"; did you mean '{shown.format(close[0])}'?" if close else ""


def _section(cls: type, table: Any, where: str, name: str, problems: list[str]) -> Any:
    """The table ``[name]`` as a ``cls``; what is wrong with it goes to ``problems`` (one line
    each, and then None), so that one run names every mistake of the file, not the first."""
    if not isinstance(table, dict):
        problems.append(f"{where}: [{name}] must be a table, got {table!r}")
        return None
    hints = get_type_hints(cls)
    known = {f.name: f for f in fields(cls)}
    before = len(problems)
    values = {}
    for key, value in table.items():
        if key not in known:
            problems.append(f"{where}: unknown key '{name}.{key}' (known keys of [{name}]: "
                            f"{', '.join(known)}){_did_you_mean(key, known)}")
            continue
        try:
            values[key] = _coerce(hints[key], value)
        except TypeError as exc:
            # Worded as the validators word a bad value: "<table>.<key> must be ..., got ...".
            problems.append(f"{where}: {name}.{key} {exc}")
    try:
        section = cls(**values)
    except ValueError as exc:
        # A validator stops at its table's first bad value: each value is tried alone, beside
        # the defaults, so that every one of them is named; the whole table's message stands
        # when only the values together are wrong. Validators name the field first
        # ("surface_sigma_vox must be > 0, got -1").
        alone, bad = [], set()
        for key, value in values.items():
            try:
                cls(**{key: value})
            except ValueError as one:
                # Kept only when it is about this value: beside the defaults, a value can fail
                # another field's check (a coarse voxel against the default sphere), which
                # is the table's own message to give, with the values the file sets.
                if str(one).startswith(key):
                    alone.append(str(one))
                    bad.add(key)
        # The other values together: a clash among them is named as well.
        try:
            cls(**{k: v for k, v in values.items() if k not in bad})
        except ValueError as rest:
            alone.append(str(rest))
        for message in dict.fromkeys(alone or [str(exc)]):
            problems.append(f"{where}: {name}.{message}")
        return None
    return section if len(problems) == before else None


def parse_config(data: dict[str, Any], *, root: Path, where: str, source: Path | None = None) -> Config:
    """Validate a parsed TOML mapping into a :class:`Config` (``where`` names it in errors).
    Every problem of the file is named, a line each, in one :class:`ConfigError`."""
    problems: list[str] = []
    for key, value in data.items():
        if key not in _SECTIONS:
            if not isinstance(value, dict):
                # `title = "x"` above every table: a key that belongs in one of them.
                owners = [name for name, cls in _SECTIONS.items()
                          if key in {f.name for f in dataclasses.fields(cls)}]
                hint = f"; it is a key of [{owners[0]}]" if owners else ""
                problems.append(f"{where}: key {key!r} is outside any table: every key goes "
                                f"under one of {', '.join(f'[{n}]' for n in _SECTIONS)}{hint}")
            else:
                problems.append(f"{where}: unknown table '[{key}]' (known tables: "
                                f"{', '.join(_SECTIONS)})"
                                + _did_you_mean(key, _SECTIONS, shown="[{}]"))
    parts = {name: _section(cls, data.get(name, {}), where, name, problems)
             for name, cls in _SECTIONS.items()}
    if problems:
        raise ConfigError("\n".join(problems))
    return Config(root=root.resolve(), source=source, **parts,
                  paths_given=frozenset(data.get("paths", {})))


def load_config(path: Path | str | None = None) -> Config:
    """Read and validate a configuration file.

    With no ``path``, ``./sitegen.toml`` is read if it exists, and the defaults are used otherwise.
    """
    if path is None:
        candidate = Path.cwd() / DEFAULT_CONFIG_NAME
        if not candidate.exists():
            return parse_config({}, root=Path.cwd(), where="(defaults)")
        path = candidate
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the configuration file ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (at byte offset {exc.start}); TOML files "
                          "are UTF-8, so save it as UTF-8") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    return parse_config(data, root=path.resolve().parent, where=str(path), source=path.resolve())
