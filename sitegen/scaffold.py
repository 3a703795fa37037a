"""``sitegen new``: a project folder that builds at once, for a study of one's own crops.

:func:`new_project` writes two files, as ``mkdocs new`` writes its configuration and first page:

``sitegen.toml``
    the configuration, with ``[paths] catalog`` set, the keys a project most often sets
    next shown commented out at their defaults, and every key of ``[analysis]`` and ``[suite]``
    commented out at its default under its meaning (every key is optional; ``sitegen/config.py``
    documents them all);
``crops.csv``
    a catalog of two phantom crops, one per preparation in one region group, which stand in for
    the project's own crops until their rows are replaced (README, "Catalogs").

``sitegen build`` in that folder then analyses the two phantoms and writes the store, the site
and the paper's files beside them; the pages and templates are sitegen's own until the project
adds ``content/pages/`` or ``templates/`` of its own. Nothing is overwritten: a folder that
already holds either file is refused, and nothing is written into it.
"""

from __future__ import annotations

from pathlib import Path

from .errors import ConfigError

__all__ = ["new_project", "config_text", "CONFIG_TEXT", "CATALOG_TEXT"]

CONFIG_TEXT = """\
# A sitegen project. In this folder, `sitegen build` analyses the crops of crops.csv and writes
# results/ (the store), site/ (the web companion) and paper/generated/ (the manuscript's
# tables and numbers). Every key is optional, and each analysis default is the published
# study's; in sitegen's own checkout, sitegen/config.py, sitegen/analysis/params.py and
# sitegen/analysis/suite.py document them all. Paths are taken from this file's folder.

[paths]
catalog = "crops.csv"             # one row per crop: README, "Catalogs"
# results = "results"
# site = "site"
# paper = "paper/generated"

[data]
# The label classes read as ECS. The study also counted basement membrane: a project that wants
# numbers comparable with the study's adds "bm" (content/study.toml does).
# ecs_classes = ["ecs"]
# scale = "s0"                    # the multiscale level read (s0: the native voxels)

[site]
# The pages' own words are Markdown: a content/pages/<page>.md beside this file (index.md for
# the Overview, methods.md, results.md, ...) replaces sitegen's page of that name, and another
# name adds a page (README, "Pages").
# title = "Extracellular-space preservation: Chemical fixation vs Rapid HPF"
# description = "Membrane topology of FIB-SEM crops: curvature, protrusion and contact gap."
# crops_note = ""                 # Markdown, said on the Overview after the count of crops
# nav = []                        # the navigation's pages in order, e.g. ["index", "results", "gallery"]
"""



def _toml_value(value) -> str:
    """A default as TOML writes it (16.0, 4, "published", [30.0, 60.0, 120.0])."""
    import json

    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    return "[" + ", ".join(_toml_value(v) for v in value) + "]"


def _commented_table(name: str, cls: type, intro: str) -> str:
    """The table ``[name]`` with every key of ``cls`` commented out at its default, each under
    its meaning, so that a project sees every setting without sitegen's source at hand."""
    import dataclasses
    import textwrap

    lines = ["", f"[{name}]", *textwrap.wrap(intro, 94, initial_indent="# ",
                                              subsequent_indent="# ")]
    default = cls()
    for f in dataclasses.fields(cls):
        lines.append(f"# {f.name} = {_toml_value(getattr(default, f.name))}")
        lines += textwrap.wrap(f.metadata.get("doc", ""), 92, initial_indent="#     ",
                               subsequent_indent="#     ")
    return "\n".join(lines) + "\n"


def config_text() -> str:
    """The new project's sitegen.toml: :data:`CONFIG_TEXT`, then ``[analysis]`` and ``[suite]``
    with every key commented out."""
    from .analysis.params import Params
    from .analysis.suite import SuiteParams

    return (CONFIG_TEXT
            + _commented_table("analysis", Params, "Metric 8, the per-crop membrane topology "
                               "(Methods): every key at the study's value, or where the study "
                               "gives none, at sitegen's. A change re-analyses every crop.")
            + _commented_table("suite", SuiteParams, "The wider metric suite the study compares "
                               "with: every key at its default. A change re-runs the suite "
                               "alone, not Metric 8."))


#: Two phantoms of the packed-cells tissue (sitegen/phantoms), one per preparation, of one
#: region group, so that every table and figure has something to show: small enough (768 nm at
#: 16 nm voxels) that the first build, the method's own figures included, takes about 20 s on
#: two cores.
CATALOG_TEXT = """\
crop,dataset,tissue,prep,region_group,anatomy,source
example1,example-chem,Liver,Chemical,Example group,A phantom standing in for a crop of yours,phantom:packed_cells?n_cells=12&size_nm=768&gap_nm=32&gap_log_sd=0.3&voxel_nm=16&seed=1
example2,example-hpf,Liver,Rapid HPF,Example group,A phantom standing in for a crop of yours,phantom:packed_cells?n_cells=12&size_nm=768&gap_nm=48&gap_log_sd=0.3&voxel_nm=16&seed=2
"""

_FILES = {"sitegen.toml": config_text, "crops.csv": lambda: CATALOG_TEXT}


def new_project(folder: Path | str) -> list[Path]:
    """Write ``sitegen.toml`` and ``crops.csv`` into ``folder`` (created if missing).

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    ConfigError
        If ``folder`` is a file, or already holds either file (nothing is written then).
    """
    folder = Path(folder).expanduser()
    if folder.exists() and not folder.is_dir():
        raise ConfigError(f"{folder}: is a file, not a folder for a new project")
    there = [name for name in _FILES if (folder / name).exists()]
    if there:
        raise ConfigError(f"{folder}: already holds {' and '.join(there)}; a new project is "
                          "written into a folder without them (nothing was written)")
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for name, text in _FILES.items():
        path = folder / name
        # "x": a file that appeared since the look above is not overwritten either.
        with path.open("x", encoding="utf-8", newline="\n") as handle:
            handle.write(text())
        written.append(path)
    return written
