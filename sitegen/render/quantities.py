"""The named quantities: one record per number the paper's text may quote.

Each :class:`Quantity` says where its number comes from (a store table cell, a figure of the
manifest, a SPEC constant, an analysis parameter, or a count derived from a table), how it is
formatted (its *kind* for :func:`sitegen.render.format.fmt`), the formatted text, and the LaTeX
macro name that ``numbers.tex`` defines for it. ``sitegen check`` and the site/paper sync test use
the same identity to find where the site shows the same number.

Macro names
-----------
Letters only (TeX control words cannot hold digits or punctuation), CamelCase, built from parts:

- overall table, per (tissue, prep): ``<Tissue><Prep><Metric><Stat>`` and ``<Tissue><Prep>N``,
  e.g. ``\\LiverChemicalAbsHMedian``, ``\\CortexHPFGapIqrHi``, ``\\HeartChemicalBdClipMedian``,
  ``\\KidneyHPFN``; the table without outlier candidates appends ``NoOutliers``.
  ``<Tissue><Prep>GapN`` counts the group's crops that have a median gap, which g's quartiles
  are taken over (``N`` counts them all).
- region-matched table: ``<Tissue><Region><Prep><Metric><Stat>``, e.g.
  ``\\LiverHepatocyteLateralChemicalAbsDMedian``; ``...NoOutliers`` and ``...GapN`` likewise.
- sensitivity: ``<Tissue><Region><Metric>Ratio`` (Chem/HPF), e.g.
  ``\\HeartIntercalatedDiscGapRatio``, and ``...RatioNoOutliers``.
- effect sizes: ``<Tissue><Region><Metric>CliffsDelta``, its score interval
  ``...CliffsDeltaScoreLo`` / ``...ScoreHi``, its bootstrap interval ``...CliffsDeltaBootLo`` /
  ``...BootHi``, ``<Tissue><Region><Metric>MannWhitneyP`` and its Benjamini-Hochberg
  ``...MannWhitneyQ``.
- counts: ``\\NCrops``, ``\\NCropsChemical``, ``\\NCropsHPF``, ``\\NCropsSynthetic``,
  ``\\NCropsElsewhere``, ``\\NCropsImported``, ``\\NUngroupedCrops``,
  ``\\NMatchedRegionGroups``, ``\\NOutlierCandidates``, ``\\NSensitivityChanged``,
  ``\\NOutlierSpreadGroups`` (screened groups more than a third of whose crops are candidates),
  ``\\OutlierMostFlagged`` of ``\\OutlierMostFlaggedN`` (the group with the largest share),
  ``\\NTissuePrepGroups`` and ``\\NTissuePrepGroupsOneVolume`` (those cut from one volume),
  ``\\NCropsWithGap`` and ``\\NCropsGapAtFloor`` (crops with a median gap, and those whose
  median gap is one working voxel).
- a per-tissue row without its region groups imaged with one preparation only (for the tissues
  that have one): ``\\LiverChemicalNBothPreps``, ``\\LiverChemicalAbsHMedianBothPreps``,
  ``...AbsDMedianBothPreps``, ``...GapMedianBothPreps``.
- the two channels' concordance: ``\\AbsHAbsDSpearman`` (Spearman's rho of the per-crop median
  |H| and |d|) and ``\\AbsHAbsDSpearmanN`` (the crops it is computed on).
- the H reading guide (SPEC 1.5): ``\\HGuideFlat`` ... ``\\HGuideSpike``, the sphere radii
  ``\\RGuideFlat`` ... (R = 1/|H|, nm) and the cylinder radii ``\\CGuideFlat`` ... (1/(2|H|),
  nm); the shapes are ``Flat``, ``GentleBend``, ``CellBody``, ``MicrovillusShaft``,
  ``MicrovillusTip`` and ``Spike``; ``\\GuideWholeCellRadiusUm`` and ``\\GuideWholeCellAbsH``, a
  whole cell body's radius (um) and its |H| (1/nm), for the guide's caption.
- parameters: ``\\WorkingVoxelNm``, ``\\ProtrusionSigmaNm``, ... (see :func:`parameter_quantities`).
- manifest figures: see :data:`FIGURES`.
- the wider suite's statistics (``numbers-suite.tex``, a file of their own: about 5,300 for the
  study): ``\\Suite<Scope><Measure><Group><Stat>``, e.g. ``\\SuiteNativeEcsFractionLiverHPFMedian``;
  scopes ``Native`` and ``Matched`` (:data:`SUITE_STATS_TABLES`), measures
  :func:`suite_measure_word`, a group a tissue or a region group after its tissue
  (``LiverHepatocyteLateral``), stats in :data:`_SUITE_STATS`; beside them the consilience
  table's ``\\SuiteConsilience<Tissue><Region><Stat>`` (:data:`_CONSILIENCE_STATS`), e.g.
  ``\\SuiteConsilienceHeartIntercalatedDiscVoronoiGapHPF``.

``<Prep>`` is ``Chemical`` or ``HPF``; ``<Metric>`` is ``AbsH`` (|H|), ``AbsD`` (|d|), ``Gap`` (g),
``BdClip``, ``Convex``, ``Protrusion``; ``<Stat>`` is ``Median``, ``IqrLo``, ``IqrHi``. Tissue and
region names are CamelCased word by word (``Space of Disse`` -> ``SpaceOfDisse``, ``DCT base`` ->
``DCTBase``), digits are spelled out (``S1`` -> ``SOne``) and other characters dropped. Two
quantities that end up with the same name are an error (:class:`QuantityError`), never a silent
overwrite.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import unicodedata
from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

import pandas as pd

from sitegen.analysis.params import Params
from sitegen.analysis.suite import SuiteParams
from sitegen.errors import SitegenError
from sitegen.render.format import fmt, kind_of
from sitegen.render.references import READING_GUIDE, WHOLE_CELL_RADIUS_NM
from sitegen.schema import METRICS, SUMMARY_COLUMNS, TABLE_KEYS
from sitegen.stats import (CONFIDENCE, OUTLIER_HIGH, OUTLIER_LOW, OUTLIER_MIN_N, PREP_CHEMICAL,
                           PREP_HPF)
from sitegen.store import Store

__all__ = ["Quantity", "QuantityError", "READING_GUIDE", "FIGURES", "TABLE_KEYS",
           "macro_word", "catalog_label_problem", "collect_quantities", "parameter_quantities",
           "quoted_parameters", "quoted_data", "quoted_config", "and_list",
           "suite_parameter_quantities", "guide_quantities", "SUITE_STATS_TABLES",
           "SUITE_NUMBER_TABLES", "number_word", "suite_measure_word"]


class QuantityError(SitegenError):
    """Two quantities share a macro name, or a name cannot be made from a label."""



@dataclass(frozen=True)
class Quantity:
    """One number the paper may quote, with where it comes from and how it reads.

    Attributes
    ----------
    macro : str
        The LaTeX macro name without the backslash; letters only.
    kind : str
        The formatter kind (:data:`sitegen.render.format.KINDS`).
    value : float or None
        The raw value (None where absent).
    text : str
        ``fmt(value, kind)``: the characters the macro expands to.
    what : str
        One line for people reading ``numbers.tex``.
    origin : str
        'table' (a store table cell), 'figure' (a manifest figure), 'constant' (a SPEC constant),
        'parameter' (an analysis or statistics parameter) or 'derived' (a count over a table).
    table, key, column : str, tuple of str, str
        For 'table': the store table, the row's key values (see :data:`TABLE_KEYS`), the column.
    figure : str
        For 'figure': the key of the figure in the manifest's measurement figures.
    count_of : str
        For a 'derived' count that is the number of rows of a store table: that table (the
        site's ``data-count-of`` attribute).
    """

    macro: str
    kind: str
    value: float | None
    text: str
    what: str
    origin: str
    table: str | None = None
    key: tuple[str, ...] = ()
    column: str | None = None
    figure: str | None = None
    count_of: str | None = None

    @property
    def data_key(self) -> str:
        """The row key as the site's ``data-key`` attribute writes it."""
        return "|".join(self.key)

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready record (``quantities.json`` beside ``numbers.tex``)."""
        out: dict[str, Any] = {"macro": self.macro, "kind": self.kind, "text": self.text,
                               "what": self.what, "origin": self.origin}
        if self.table is not None:
            out.update(table=self.table, key=self.data_key, column=self.column)
        if self.figure is not None:
            out["figure"] = self.figure
        if self.count_of is not None:
            out["count_of"] = self.count_of
        return out


def _quantity(macro: str, value: Any, kind: str, what: str, origin: str,
              **identity: Any) -> Quantity:
    number = None if value is None or (isinstance(value, float) and math.isnan(value)) else value
    return Quantity(macro=macro, kind=kind, value=None if number is None else float(number),
                    text=fmt(number, kind), what=what, origin=origin, **identity)


# ---------------------------------------------------------------------------------------------
# Names
# ---------------------------------------------------------------------------------------------

_DIGITS = ("Zero", "One", "Two", "Three", "Four", "Five", "Six", "Seven", "Eight", "Nine")
_MACRO_RE = re.compile(r"^[A-Za-z]+$")

#: How each prep reads in a macro name.
PREP_WORDS: Mapping[str, str] = {PREP_CHEMICAL: "Chemical", PREP_HPF: "HPF"}

#: How each summarised per-crop column reads in a macro name.
METRIC_WORDS: Mapping[str, str] = {
    "abs_curvature_p50_nm-1": "AbsH",
    "abs_deviation_p50_nm": "AbsD",
    "gap_p50_nm": "Gap",
    "frac_convex": "Convex",
    "frac_protrusion": "Protrusion",
    "gap_bounded_frac": "BdClip",
}
#: The sensitivity / effect-size tables' short metric names, as in :data:`METRIC_WORDS`.
SHORT_METRIC_WORDS: Mapping[str, str] = {m: METRIC_WORDS[c] for m, c in METRICS.items()}
STAT_WORDS: Mapping[str, str] = {"_median": "Median", "_iqr_lo": "IqrLo", "_iqr_hi": "IqrHi"}
_STAT_WHAT: Mapping[str, str] = {"_median": "median", "_iqr_lo": "first quartile",
                                 "_iqr_hi": "third quartile"}


def macro_word(label: str) -> str:
    """A label (tissue, region group, prep) as letters-only CamelCase for a macro name.

    Accents are dropped (``Rétine`` -> ``Retine``); words are split at anything that is not a
    letter or digit; each word keeps its own letters' case after an upper-cased first letter (so
    acronyms stay: ``DCT base`` -> ``DCTBase``), and each digit is spelled out (``S1`` ->
    ``SOne``, ``10`` -> ``OneZero``).

    Raises
    ------
    QuantityError
        If the label holds no letter or digit at all.
    """
    # Accented letters lose their accents first (Retine, not R-tine): NFKD splits each into its
    # base letter and a combining mark, which is then dropped with the other non-ASCII.
    label = unicodedata.normalize("NFKD", label).encode("ascii", "ignore").decode("ascii")
    out = []
    for word in re.split(r"[^A-Za-z0-9]+", label):
        spelled = "".join(_DIGITS[int(c)] if c.isdigit() else c for c in word)
        if spelled:
            out.append(spelled[0].upper() + spelled[1:])
    name = "".join(out)
    if not name:
        raise QuantityError(f"cannot make a macro name from the label {label!r}: it has no letter "
                            "or digit")
    return name


def catalog_label_problem(entries: Iterable[Any]) -> str | None:
    """The first catalog label the paper could not name, or None: a tissue or region group with
    no letter or digit, two spellings of one field that give the same macro word ('Cortex'
    and 'cortex'), or a tissue that reads as another tissue with its region group ('LiverZone'
    against 'Liver' with 'Zone'). Checked before any analysis, so that the paper cannot fail at
    the end of a build; ``entries`` are catalog entries (``tissue``, ``region_group``, ``row``).
    One region group name in two tissues is allowed: the tables, the statistics and the macros
    key a region group by its tissue too (the suite's statistics name it "lateral (Kidney)")."""
    for field_name in ("tissue", "region_group"):
        words: dict[str, tuple[str, int]] = {}
        for entry in entries:
            label = getattr(entry, field_name)
            if field_name == "region_group" and not label:
                continue
            try:
                word = macro_word(label)
            except QuantityError:
                return (f"row {entry.row} ({entry.crop}): field {field_name!r}: {label!r} has no "
                        "letter or digit, so the paper's macros cannot name it")
            first = words.setdefault(word, (label, entry.row))
            if first[0] != label:
                return (f"row {entry.row} ({entry.crop}): field {field_name!r}: {label!r} and "
                        f"{first[0]!r} (row {first[1]}) read alike in the paper's macros "
                        f"({word}); spell them the same or apart")
    # Across the fields: a macro's name starts with its tissue's word, then its region group's
    # for a group's row, so tissue 'LiverZone' and tissue 'Liver' with group 'Zone' would share
    # every macro of that stem.
    stems: dict[str, tuple[str, int]] = {}
    for entry in entries:
        tissue = macro_word(entry.tissue)
        named = [(tissue, f"tissue {entry.tissue!r}")]
        if entry.region_group:
            named.append((tissue + macro_word(entry.region_group),
                          f"tissue {entry.tissue!r} with region group {entry.region_group!r}"))
        for stem, what in named:
            first = stems.setdefault(stem, (what, entry.row))
            if first[0] != what:
                return (f"row {entry.row} ({entry.crop}): {what} and {first[0]} (row "
                        f"{first[1]}) read alike in the paper's macros ({stem}...); spell "
                        "them apart")
    return None


#: The tissues of the study (SPEC): a catalog may hold others, and one that resembles one of
#: these is more often a typo, which would make a group (and a row of every table) of its own.
STUDY_TISSUES = ("Cortex", "Heart", "Kidney", "Liver")


def unfamiliar_tissues(entries: Iterable[Any]) -> list[str]:
    """One line per catalog tissue that looks like a slip for another (a warning, not an
    error): not one of :data:`STUDY_TISSUES` but close to one of them ('Kidny', 'liver'), or
    close to another tissue of the catalog with at least as many crops ('retina' beside
    'Retina'). Each line names the tissue's crops and the tissue it resembles. A tissue of a
    project's own that resembles none ('Retina' alone) is no slip and gets no line: a project
    of its own is not warned at every build for not being the study."""
    import difflib

    crops: dict[str, list[str]] = {}
    for entry in entries:
        crops.setdefault(entry.tissue, []).append(entry.crop)
    lines = []
    for tissue, names in sorted(crops.items()):
        if tissue in STUDY_TISSUES:
            continue
        ours = [t for t in sorted(crops) if t != tissue and t not in STUDY_TISSUES
                and len(crops[t]) >= len(names)]
        for candidates, where in ((STUDY_TISSUES, "study"), (ours, "catalog")):
            close = ([t for t in candidates if t.casefold() == tissue.casefold()]
                     or difflib.get_close_matches(tissue, candidates, n=1, cutoff=0.6))
            if close:
                break
        if not close:
            continue
        listed = f"{len(names)} crop(s): {', '.join(names[:5])}{', ...' if len(names) > 5 else ''}"
        if where == "study":
            lines.append(f"tissue {tissue!r} ({listed}) is not one of the study's tissues "
                         f"({', '.join(STUDY_TISSUES)}); it makes a group of its own; did you "
                         f"mean {close[0]!r}?")
        else:
            lines.append(f"tissue {tissue!r} ({listed}) makes a group of its own, apart from "
                         f"{close[0]!r} ({len(crops[close[0]])} crop(s)); did you mean "
                         f"{close[0]!r}?")
    return lines


def _prep_word(prep: str) -> str:
    return PREP_WORDS.get(prep) or macro_word(prep)


# ---------------------------------------------------------------------------------------------
# Constants and parameters
# ---------------------------------------------------------------------------------------------

def guide_quantities() -> list[Quantity]:
    """``\\HGuide<Name>`` (1/nm), ``\\RGuide<Name>`` (R = 1/|H|, nm) and ``\\CGuide<Name>``
    (the cylinder radius 1/(2|H|), nm) for each guide line."""
    out = []
    for entry in READING_GUIDE:
        # The guide's values are definitions (SPEC), printed exactly as SPEC gives them.
        out.append(_quantity(f"HGuide{entry.name}", entry.h_per_nm, "parameter",
                             f"reading guide: |H| of a {entry.meaning} (1/nm)", "constant"))
        # A radius in whole nm: the 'sigma' kind is the formatter's whole-nm length.
        out.append(_quantity(f"RGuide{entry.name}", entry.radius_nm, "sigma",
                             f"reading guide: R = 1/|H| of a {entry.meaning} (nm)", "constant"))
        out.append(_quantity(f"CGuide{entry.name}", entry.cylinder_radius_nm, "sigma",
                             f"reading guide: cylinder radius 1/(2|H|) of a {entry.meaning} (nm)",
                             "constant"))
    # The caveat on "cell body": a whole cell's radius, and its far smaller |H|.
    out.append(_quantity("GuideWholeCellRadiusUm", WHOLE_CELL_RADIUS_NM / 1000, "count",
                         "reading guide: radius of a whole cell body (um)", "constant"))
    out.append(_quantity("GuideWholeCellAbsH", 1 / WHOLE_CELL_RADIUS_NM, "parameter",
                         "reading guide: |H| of a sphere of a whole cell body's radius (1/nm)",
                         "constant"))
    return out


def and_list(items: Sequence[str], conjunction: str = "and") -> str:
    """'a', 'a and b', 'a, b and c' (or, with ``conjunction="or"``, 'a, b or c'). A list that
    holds markupsafe ``Markup`` spans stays markup (and plain strings among them are
    escaped)."""
    items = list(items)
    if len(items) < 2:
        return items[0] if items else ""
    from markupsafe import Markup

    kind = Markup if any(isinstance(item, Markup) for item in items) else type(items[0])
    return kind(", ").join(items[:-1]) + kind(f" {conjunction} ") + items[-1]


def quoted_parameters(analysis: Params, suite: SuiteParams, manifest: Mapping[str, Any]
                      ) -> tuple[Params, SuiteParams, list[str]]:
    """The parameters the site and the paper quote: those the store's numbers were computed with.

    They are the configuration's, except when every crop the store computed records other values
    (a render-only build, or ``serve --render-only``, after an edit of ``sitegen.toml``): then the
    recorded ones, which describe the numbers shown beside them. Each difference is returned as
    a line to warn with; so is a store whose crops record different values (a partial rebuild),
    for which the configuration's are quoted. A store that records none (imported rows) quotes
    the configuration's.

    Returns
    -------
    (Params, SuiteParams, list of str)
    """
    entries = [e for e in manifest.get("crops", {}).values() if isinstance(e, Mapping)]
    notes: list[str] = []
    out = []
    for section, current, key in (("analysis", analysis, "params"), ("suite", suite, "suite")):
        recorded = [e[key] for e in entries if isinstance(e.get(key), Mapping)]
        if not recorded:
            out.append(current)
            continue
        if len({json.dumps(r, sort_keys=True, default=str) for r in recorded}) > 1:
            notes.append(f"the store's crops were computed with different [{section}] "
                         "parameters (a partial rebuild); the pages and the paper quote the "
                         "configuration's, and a build brings every crop in line with them")
            out.append(current)
            continue
        values = {f.name: tuple(v) if isinstance(v := recorded[0][f.name], list) else v
                  for f in dataclasses.fields(current) if f.name in recorded[0]}
        try:
            quoted = dataclasses.replace(current, **values)
        except (TypeError, ValueError) as exc:
            notes.append(f"the store's recorded [{section}] parameters are not valid ({exc}); "
                         "the pages and the paper quote the configuration's")
            out.append(current)
            continue
        differ = [f"{f.name} = {getattr(quoted, f.name)!r} (the configuration: "
                  f"{getattr(current, f.name)!r})" for f in dataclasses.fields(current)
                  if getattr(quoted, f.name) != getattr(current, f.name)]
        if differ:
            notes.append(f"the store's results were computed with [{section}] "
                         f"{'; '.join(differ)}; the site and the paper quote those, which describe "
                         "the numbers they show (a build without --render-only recomputes with the "
                         "configuration's)")
        out.append(quoted)
    return out[0], out[1], notes


def quoted_data(data: Any, manifest: Mapping[str, Any]) -> tuple[Any, list[str]]:
    """The ``[data]`` settings the site and the paper quote: the ECS classes and the scale level
    the store's crops were read with.

    As :func:`quoted_parameters` does for the analysis: the configuration's, except when every
    crop the store computed records another value of a key (a render-only build after an edit of
    ``[data]``), whose recorded value then describes the numbers and is quoted, with a line to
    warn with. Crops that record different values (a partial rebuild), or none at all
    (imported rows), leave the configuration's, the former with a line.

    Returns
    -------
    (DataConfig, list of str)
    """
    entries = [e["source"] for e in manifest.get("crops", {}).values()
               if isinstance(e, Mapping) and isinstance(e.get("source"), Mapping)]
    notes: list[str] = []
    values: dict[str, Any] = {}
    for key in ("ecs_classes", "scale"):
        recorded = {json.dumps(e[key]) for e in entries if key in e}
        if not recorded:
            continue
        if len(recorded) > 1:
            notes.append(f"the store's crops were read with different [data] {key} (a partial "
                         "rebuild); the pages and the paper quote the configuration's, and a "
                         "build brings every crop in line with it")
            continue
        value = json.loads(next(iter(recorded)))
        value = tuple(value) if isinstance(value, list) else value
        if value != getattr(data, key):
            values[key] = value
            notes.append(f"the store's crops were read with [data] {key} = {value!r} (the "
                         f"configuration: {getattr(data, key)!r}); the site and the paper quote "
                         "that, which describes the numbers they show (a build without "
                         "--render-only reads the crops again with the configuration's)")
    try:
        return (dataclasses.replace(data, **values) if values else data), notes
    except (TypeError, ValueError) as exc:
        return data, [f"the store's recorded [data] settings are not valid ({exc}); the pages "
                      "and the paper quote the configuration's"]


def quoted_config(config: Any, manifest: Mapping[str, Any]) -> tuple[Any, list[str]]:
    """The configuration as a render of this store quotes it: its ``[analysis]``, ``[suite]``
    and ``[data]`` replaced by :func:`quoted_parameters` and :func:`quoted_data`, with their
    lines to warn with. The site records the inputs it was rendered from with these, and
    ``sitegen check`` compares the site against the same, so that a site rendered from a store
    computed with other settings is not called stale for showing that store's."""
    analysis, suite, notes = quoted_parameters(config.analysis, config.suite, manifest)
    read_with, data_notes = quoted_data(config.data, manifest)
    return (dataclasses.replace(config, analysis=analysis, suite=suite, data=read_with),
            [*notes, *data_notes])


def parameter_quantities(params: Params) -> list[Quantity]:
    """The pipeline's and the statistics' parameters the methods text quotes.

    Each is printed in the shortest form that is exact ('parameter'), as the site prints it: a
    configured 12.5 nm voxel reads 12.5, and the smoothing of 1.25 of those voxels 15.625 nm
    (a whole-nm reading would give 12 and 16, and the site's 1.2 voxels of 12 nm would imply
    14.4). Counts are counts; the outlier multiples the two-decimal 'ratio' kind (the site's
    too); a set share of vertices 'percent_parameter' (shortest form: 50, not 50.0).
    """
    p = params
    rows = [
        ("WorkingVoxelNm", p.working_voxel_nm, "parameter", "working grid voxel edge (nm)"),
        ("SurfaceSigmaNm", p.surface_sigma_vox * p.working_voxel_nm, "parameter",
         "Gaussian smoothing of the cell mask before marching cubes (nm)"),
        ("SurfaceLevel", p.surface_level, "parameter", "marching-cubes iso-level"),
        ("DownsampleThreshold", p.downsample_threshold, "parameter",
         "block-mean threshold of the box downsampling"),
        ("BBoxPadNm", p.bbox_pad_vox * p.working_voxel_nm, "parameter",
         "padding around the cell's bounding box (nm)"),
        ("CalibrationRadiusNm", p.calibration_radius_nm, "parameter",
         "radius of the sign-calibration sphere (nm)"),
        ("ProtrusionSigmaNm", p.protrusion_sigma_nm, "parameter",
         "sigma_d: protrusion smoothing scale and wall band (nm)"),
        ("ProtrusionLambda", p.protrusion_lambda, "parameter",
         "random-walk smoothing step lambda"),
        ("EcsFacingRadiusNm", p.ecs_facing_radius_vox * p.working_voxel_nm, "parameter",
         "an ECS voxel within this distance makes a vertex ECS-facing (nm, max-norm)"),
        ("EcsDilateRings", p.ecs_dilate_rings, "count", "ring steps of the ECS-facing dilation"),
        ("PatchFaceVertexPercent", p.patch_face_vertex_frac, "percent_parameter",
         "share of ECS-facing vertices that puts a face in the patch (%)"),
        ("CapTrimNm", p.cap_trim_vox * p.working_voxel_nm, "parameter",
         "patch faces this close to a volume face are dropped (nm)"),
        ("OutlierHigh", OUTLIER_HIGH, "ratio", "outlier screen: above this multiple of the median"),
        ("OutlierLow", OUTLIER_LOW, "ratio", "outlier screen: below this multiple of the median"),
        ("OutlierMinN", OUTLIER_MIN_N, "count", "outlier screen: smallest group screened"),
        ("ConfidencePercent", CONFIDENCE, "percent_parameter",
         "level of the Cliff's delta intervals (%)"),
    ]
    return [_quantity(name, value, kind, what, "parameter") for name, value, kind, what in rows]


def suite_parameter_quantities(suite: SuiteParams) -> list[Quantity]:
    """The wider suite's parameters (``[suite]``) the methods text quotes, each in the shortest
    form that is exact (a configured 12.5 nm reads 12.5, not 12)."""
    rows = [
        ("SuiteMatchedVoxelNm", suite.matched_voxel_nm, "parameter",
         "the common voxel edge of the resolution-matched suite (nm)"),
        ("SuiteNarrowWidthNm", suite.narrow_width_nm, "parameter",
         "ECS widths below this are the narrow ones (nm)"),
        ("SuiteProtrusionSmoothingNm", suite.protrusion_smoothing_nm, "parameter",
         "protrusions are extremes of the deviation from this Gaussian smoothing (nm)"),
        ("SuiteProtrusionRadiusNm", suite.protrusion_radius_nm, "parameter",
         "a protrusion is the largest deviation within this distance (nm)"),
        ("SuiteProtrusionAmplitudeNm", suite.protrusion_amplitude_nm, "parameter",
         "a protrusion stands this far above its neighbourhood's lowest deviation (nm)"),
        ("SuiteFlatCurvature", suite.flat_curvature_per_nm, "parameter",
         "|H| at or below this is flat in the curvature shares (1/nm)"),
        ("SuiteCurvatureTrimNm", suite.curvature_face_trim_nm, "parameter",
         "the curvature shares are read this far from the crop's faces (nm)"),
        ("SuiteMinCellVolumeNm", suite.min_cell_volume_nm3, "parameter",
         "cells of at least this volume enter S/V, the cell density and the membrane metrics "
         "(nm^3)"),
    ]
    out = [_quantity(name, value, kind, what, "parameter") for name, value, kind, what in rows]
    from sitegen.suite_stats import NEGLIGIBLE_DELTA

    from sitegen.analysis.suite import SuiteParams

    out.append(_quantity("SuiteFlatCurvatureDefault", SuiteParams().flat_curvature_per_nm,
                         "parameter", "the default flat cut, the one the study's published "
                         "curvature shares pin down (1/nm)", "constant"))
    from sitegen.analysis.roughness import FACE_TRIM_VOX, TRIM_SCALES

    out.append(_quantity("SuiteMembraneFaceTrimVox", FACE_TRIM_VOX, "parameter",
                         "the suite's membrane is kept farther than this many voxels from every "
                         "crop face", "constant"))
    out.append(_quantity("SuiteRoughnessFaceTrim", TRIM_SCALES, "parameter",
                         "a roughness scale s is read farther than this many s from the crop's "
                         "faces", "constant"))
    from sitegen.suite_stats import MIN_N

    out.append(_quantity("SuiteMinN", MIN_N, "count", "crops of each preparation a group needs "
                         "for the suite's statistics", "constant"))
    out.append(_quantity("SuiteNegligibleDelta", NEGLIGIBLE_DELTA, "parameter",
                         "|Cliff's delta| below this is negligible ('approx')", "constant"))
    # The roughness scales as one phrase ("30, 60 and 120"), however many are configured, so
    # that the text quoting them cannot lose or lack one; each value as the formatter prints it.
    scales = [fmt(v, "parameter") for v in suite.roughness_scales_nm]
    phrase = and_list(scales)
    out.append(Quantity(macro="SuiteRoughnessScalesNm", kind="parameter", value=None,
                        text=phrase, what="the roughness scales: Gaussian sigmas of the "
                        "smoothing (nm)", origin="parameter"))
    return out


# ---------------------------------------------------------------------------------------------
# Manifest figures
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Figure:
    """A measured figure of the pipeline kept in the manifest (``store.measurements.figures``)."""

    key: str
    macro: str
    kind: str
    what: str


#: Where the figures live under ``manifest["store"]``: a figure's full path is this plus its key.
FIGURES_PATH = ("measurements", "figures")


#: The measurement figures the methods text quotes, by their key in
#: ``manifest["store"]["measurements"]["figures"]`` (written by the build from
#: :func:`sitegen.analysis.calibration.measurement_figures`). A figure the manifest lacks (a
#: render-only store has none) reads ``n/a``, and ``\\ifSitegenMeasured`` in numbers.tex is false
#: unless every figure is present.
FIGURES: tuple[Figure, ...] = (
    Figure("flat_tilted_abs_curvature_p50_nm-1", "FlatNoiseFloorAbsH", "curvature",
           "median |H| of a tilted flat membrane: the curvature channel's noise floor (1/nm)"),
    Figure("flat_tilted_abs_deviation_p50_nm", "FlatNoiseFloorAbsD", "length",
           "median |d| of a tilted flat membrane: the protrusion channel's noise floor (nm)"),
    Figure("cylinder_radius_nm", "CylinderRadiusNm", "sigma",
           "radius of the thin test cylinder (nm)"),
    Figure("cylinder_curvature_bias", "CylinderBiasPercent", "percent",
           "median H of the thin cylinder over its true H, minus one (%)"),
    Figure("protrusion_mean_edge_nm", "ProtrusionMeanEdgeNm", "length",
           "mean edge length h of the sinusoid test meshes (nm)"),
    Figure("protrusion_iterations_published", "ProtrusionIterationsPublished", "count",
           "published smoothing iteration count on the test meshes"),
    Figure("protrusion_iterations_calibrated", "ProtrusionIterationsCalibrated", "count",
           "calibrated smoothing iteration count on the test meshes"),
    Figure("protrusion_sigma_eff_published_nm", "EffectiveProtrusionSigma", "sigma",
           "effective Gaussian scale of the published protrusion smoothing (nm)"),
    Figure("protrusion_sigma_eff_calibrated_nm", "CalibratedProtrusionSigma", "sigma",
           "effective Gaussian scale of the calibrated protrusion smoothing (nm)"),
)


def measurement_figures(manifest: Mapping[str, Any]) -> Mapping[str, Any]:
    """``manifest["store"]["measurements"]["figures"]`` (:data:`FIGURES_PATH`), or ``{}``."""
    node: Any = manifest.get("store", {})
    for part in FIGURES_PATH:
        node = node.get(part, {}) if isinstance(node, Mapping) else {}
    return node if isinstance(node, Mapping) else {}


def figure_value(figures: Mapping[str, Any], key: str) -> float | None:
    """One figure of :func:`measurement_figures` as a float, or None where it was not measured
    (or is not a number)."""
    value = figures.get(key)
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    return None


def has_all_figures(manifest: Mapping[str, Any]) -> bool:
    """Whether the manifest holds every figure of :data:`FIGURES` as a number."""
    figures = measurement_figures(manifest)
    return all(figure_value(figures, fig.key) is not None for fig in FIGURES)


def figure_quantities(manifest: Mapping[str, Any]) -> list[Quantity]:
    """One quantity per :data:`FIGURES` entry; a figure the manifest lacks reads ``n/a``.

    Every macro is defined either way, so a text that quotes one never meets an undefined
    control sequence; ``\\ifSitegenMeasured`` (:func:`has_all_figures`) lets it say instead that
    the store holds no measurements.
    """
    figures = measurement_figures(manifest)
    return [_quantity(fig.macro, figure_value(figures, fig.key), fig.kind, fig.what, "figure",
                      figure=fig.key) for fig in FIGURES]


# ---------------------------------------------------------------------------------------------
# Table quantities
# ---------------------------------------------------------------------------------------------

def _cell(table: str, row: pd.Series, column: str, macro: str, what: str) -> Quantity:
    key = tuple(str(row[k]) for k in TABLE_KEYS[table])
    return _quantity(macro, row[column], kind_of(column), what, "table", table=table, key=key,
                     column=column)


def _summary_quantities(table: str, df: pd.DataFrame, suffix: str) -> list[Quantity]:
    out = []
    regional = "region_group" in TABLE_KEYS[table]
    for _, row in df.iterrows():
        stem = macro_word(row["tissue"])
        label = row["tissue"]
        if regional:
            stem += macro_word(row["region_group"])
            label += f" / {row['region_group']}"
        stem += _prep_word(row["prep"])
        label += f" / {row['prep']}{' (outlier candidates excluded)' if suffix else ''}"
        out.append(_cell(table, row, "n_crops", f"{stem}N{suffix}", f"{label}: crops"))
        for col in SUMMARY_COLUMNS:
            for stat, word in STAT_WORDS.items():
                out.append(_cell(table, row, col + stat, f"{stem}{METRIC_WORDS[col]}{word}{suffix}",
                                 f"{label}: {_STAT_WHAT[stat]} across crops of {col}"))
    return out


def _sensitivity_quantities(df: pd.DataFrame) -> list[Quantity]:
    out = []
    for _, row in df.iterrows():
        stem = macro_word(row["tissue"]) + macro_word(row["region_group"])
        label = f"{row['tissue']} / {row['region_group']}"
        for metric, word in SHORT_METRIC_WORDS.items():
            for suffix, note in (("", ""), ("_no_outliers", " (outlier candidates excluded)")):
                column = f"{metric}_ratio_chem_over_hpf{suffix}"
                macro = f"{stem}{word}Ratio{'NoOutliers' if suffix else ''}"
                out.append(_cell("sensitivity", row, column, macro,
                                 f"{label}: Chem/HPF ratio of the median {word}{note}"))
    return out


def _effect_quantities(df: pd.DataFrame) -> list[Quantity]:
    out = []
    for _, row in df.iterrows():
        stem = (macro_word(row["tissue"]) + macro_word(row["region_group"])
                + SHORT_METRIC_WORDS.get(row["metric"], macro_word(row["metric"])))
        label = f"{row['tissue']} / {row['region_group']} / {row['metric']}"
        out.append(_cell("effect_sizes", row, "cliffs_delta", f"{stem}CliffsDelta",
                         f"{label}: Cliff's delta, Chemical vs HPF"))
        # Both intervals, each named: the bootstrap's collapses to +-1 where the preparations do
        # not overlap, so the methods text (and a manuscript) quotes the score interval.
        for column, word, what in (("score95", "Score", "Newcombe's score interval"),
                                   ("ci95", "Boot", "percentile-bootstrap interval")):
            out.append(_cell("effect_sizes", row, f"{column}_lo", f"{stem}CliffsDelta{word}Lo",
                             f"{label}: lower end of its {what}"))
            out.append(_cell("effect_sizes", row, f"{column}_hi", f"{stem}CliffsDelta{word}Hi",
                             f"{label}: upper end of its {what}"))
        out.append(_cell("effect_sizes", row, "mann_whitney_p", f"{stem}MannWhitneyP",
                         f"{label}: exact permutation p-value of the Mann-Whitney test"))
        out.append(_cell("effect_sizes", row, "mann_whitney_q", f"{stem}MannWhitneyQ",
                         f"{label}: Benjamini-Hochberg q-value of that p over the table"))
    return out


#: The wider suite's statistics tables, and how each scope reads in a macro name.
SUITE_STATS_TABLES: Mapping[str, str] = {"suite_stats_native": "Native",
                                         "suite_stats_matched": "Matched"}
_SCOPE_WHAT = {"Native": "at each crop's native voxel",
               "Matched": "matched to one voxel size"}

#: How each suite measure reads in a macro name (a column of a configured scale or threshold
#: adds its value in words: ``roughness_rms_nm_p60`` -> ``RoughnessSixtyNm``).
SUITE_MEASURE_WORDS: Mapping[str, str] = {
    "ecs_fraction": "EcsFraction",
    "cell_fraction": "CellFraction",
    "narrow_fraction": "NarrowShare",
    "sa_v_ecs_per_nm": "SurfaceToVolume",
    "cell_density_per_um3": "CellDensity",
    "fraction_convex": "ConvexShare",
    "fraction_concave": "ConcaveShare",
    "fraction_flat": "FlatShare",
    "curvature_std_per_nm": "CurvatureSD",
    "protrusion_density_per_um2": "ProtrusionDensity",
    "indentation_density_per_um2": "IndentationDensity",
}
#: Column prefix -> (word before the value, word after it).
SUITE_SCALED_WORDS: Mapping[str, tuple[str, str]] = {
    "narrow_percentiles_nm_p": ("NarrowHalfWidthP", ""),
    "percentiles_nm_p": ("VoronoiGapP", ""),
    "contact_fractions_p": ("ContactShareUnder", "Nm"),
    "roughness_rms_nm_p": ("Roughness", "Nm"),
}
#: (column, macro word, what) of each statistic of a suite row; ``{interval}`` and
#: ``{p_method}`` are filled in per row.
_SUITE_STATS: tuple[tuple[str, str, str], ...] = (
    ("n_chem", "NChemical", "Chemical crops"),
    ("n_hpf", "NHPF", "Rapid HPF crops"),
    ("chem_median", "ChemicalMedian", "median across Chemical crops"),
    ("chem_ci_lo", "ChemicalCiLo", "lower end of the {interval} of the Chemical median"),
    ("chem_ci_hi", "ChemicalCiHi", "upper end of the {interval} of the Chemical median"),
    ("hpf_median", "HPFMedian", "median across Rapid HPF crops"),
    ("hpf_ci_lo", "HPFCiLo", "lower end of the {interval} of the Rapid HPF median"),
    ("hpf_ci_hi", "HPFCiHi", "upper end of the {interval} of the Rapid HPF median"),
    ("diff_median", "DiffMedian", "Chemical median minus Rapid HPF median"),
    ("diff_ci_lo", "DiffCiLo", "lower end of the {interval} of that difference"),
    ("diff_ci_hi", "DiffCiHi", "upper end of the {interval} of that difference"),
    ("cliff_delta", "CliffsDelta", "Cliff's delta, Chemical vs Rapid HPF"),
    ("mw_p", "MannWhitneyP", "Mann-Whitney p-value ({p_method})"),
    ("mw_q", "MannWhitneyQ", "Benjamini-Hochberg q-value of that p over the scope's rows"),
)

_ONES = ("Zero", "One", "Two", "Three", "Four", "Five", "Six", "Seven", "Eight", "Nine", "Ten",
         "Eleven", "Twelve", "Thirteen", "Fourteen", "Fifteen", "Sixteen", "Seventeen",
         "Eighteen", "Nineteen")
_TENS = ("", "", "Twenty", "Thirty", "Forty", "Fifty", "Sixty", "Seventy", "Eighty", "Ninety")


def number_word(text: str) -> str:
    """A scale or threshold as it reads in a macro name: ``"60"`` -> ``Sixty``, ``"120"`` ->
    ``OneHundredTwenty``, ``"12.5"`` -> ``TwelvePointFive`` (the decimals digit by digit).
    Numbers from 10^6 up, or not plain decimals, are spelled digit by digit
    (:func:`macro_word`)."""
    whole, _, decimals = text.partition(".")
    if not whole.isdigit() or (decimals and not decimals.isdigit()) or len(whole) > 6:
        return macro_word(text)

    def below_thousand(n: int) -> str:
        out = ""
        if n >= 100:
            out, n = _ONES[n // 100] + "Hundred", n % 100
        if n >= 20:
            out, n = out + _TENS[n // 10], n % 10
            return out + (_ONES[n] if n else "")
        return out + (_ONES[n] if n or not out else "")

    n = int(whole)
    word = (below_thousand(n // 1000) + "Thousand" if n >= 1000 else "") \
        + (below_thousand(n % 1000) if n % 1000 or n < 1000 else "")
    return word + ("Point" + "".join(_DIGITS[int(c)] for c in decimals) if decimals else "")


def suite_measure_word(column: str) -> str:
    """The macro word of a suite measure's column (:data:`SUITE_MEASURE_WORDS`,
    :data:`SUITE_SCALED_WORDS`; any other column as :func:`macro_word` spells it)."""
    if column in SUITE_MEASURE_WORDS:
        return SUITE_MEASURE_WORDS[column]
    # The longest prefix first: "narrow_percentiles_nm_p" before "percentiles_nm_p".
    for prefix in sorted(SUITE_SCALED_WORDS, key=len, reverse=True):
        if column.startswith(prefix) and column[len(prefix):]:
            before, after = SUITE_SCALED_WORDS[prefix]
            return before + number_word(column[len(prefix):]) + after
    return macro_word(column)


def _region_groups_of(crops: pd.DataFrame | None) -> dict[str, tuple[str, str]]:
    """The (tissue, region group) each region-group name of the statistics stands for, as
    :func:`sitegen.suite_stats.region_group_names` names them from these per-crop rows."""
    from sitegen.suite_stats import region_group_names

    if crops is None or crops.empty:
        return {}
    pairs = {(str(r), str(t)) for r, t in zip(crops["region_group"].fillna(""),
                                              crops["tissue"].fillna("")) if str(r)}
    return {name: (t, r) for (r, t), name in region_group_names(pairs).items()}


def _suite_quantities(table: str, df: pd.DataFrame, crops_of: Mapping[str, pd.DataFrame | None],
                      per_crop: pd.DataFrame) -> list[Quantity]:
    """``\\Suite<Scope><Measure><Group><Stat>`` for every row of a suite statistics table.

    ``<Group>`` is the tissue, or for a region group its tissue and its name, as the
    region-matched macros name it (``LiverHepatocyteLateral``). A region group's row names it
    alone, or "name (Tissue)" where two tissues share it, among the crops of the per-crop suite
    table the row was computed from (``crops_of[metric]``): those crops say whose it is, since
    a crop without that table's row may make a shared name plain there. Where that table
    cannot say (a store whose per-crop suite table is gone), Metric 8's per-crop table does,
    and a name neither knows is spelled as it is.
    """
    from sitegen.suite_stats import display_label

    scope = SUITE_STATS_TABLES[table]
    groups = {metric: _region_groups_of(crops) for metric, crops in crops_of.items()}
    fallback = _region_groups_of(per_crop)
    out = []
    for _, row in df.iterrows():
        value = str(row["group_value"])
        found = (groups.get(str(row["metric"]), {}).get(value) or fallback.get(value)
                 if row["group_type"] == "region_group" else None)
        if found is not None:
            group, where = macro_word(found[0]) + macro_word(found[1]), " / ".join(found)
        else:
            group, where = macro_word(value), value
        stem = f"Suite{scope}{suite_measure_word(str(row['column']))}{group}"
        label = (f"wider suite {_SCOPE_WHAT[scope]}: "
                 f"{display_label(str(row['column']), str(row['label']))}, {where}")
        fill = {"interval": f"{CONFIDENCE * 100:g} % percentile-bootstrap interval",
                "p_method": str(row["p_method"])}
        for column, word, what in _SUITE_STATS:
            out.append(_cell(table, row, column, stem + word,
                             f"{label}: {what.format(**fill)}"))
    return out


#: (column, macro word, what) of each number of a consilience row (``agree`` is a yes/no).
_CONSILIENCE_STATS: tuple[tuple[str, str, str], ...] = (
    ("n_chem", "NChemical", "Chemical crops"),
    ("n_hpf", "NHPF", "Rapid HPF crops"),
    ("m5_chem_nm", "VoronoiGapChemical",
     "median Voronoi gap (Metric 5) of the Chemical crops (nm)"),
    ("m5_hpf_nm", "VoronoiGapHPF", "median Voronoi gap (Metric 5) of the Rapid HPF crops (nm)"),
    ("m8_chem_nm", "ContactGapChemical", "median contact gap g (Metric 8) of the Chemical crops "
     "(nm)"),
    ("m8_hpf_nm", "ContactGapHPF", "median contact gap g (Metric 8) of the Rapid HPF crops (nm)"),
    ("m5_delta", "VoronoiGapCliffsDelta",
     "Cliff's delta of the Voronoi gap, Chemical vs Rapid HPF"),
    ("m8_delta", "ContactGapCliffsDelta",
     "Cliff's delta of the contact gap, Chemical vs Rapid HPF"),
)


def _consilience_quantities(df: pd.DataFrame) -> list[Quantity]:
    """``\\SuiteConsilience<Tissue><Region><Stat>``: Metric 5's Voronoi gap beside Metric 8's
    contact gap per region group (the wider suite page's consilience table)."""
    out = []
    for _, row in df.iterrows():
        stem = "SuiteConsilience" + macro_word(row["tissue"]) + macro_word(row["region_group"])
        label = f"consilience, {row['tissue']} / {row['region_group']}"
        out += [_cell("consilience", row, column, stem + word, f"{label}: {what}")
                for column, word, what in _CONSILIENCE_STATS]
    return out


#: The tables whose numbers go to ``numbers-suite.tex`` (the wider suite's page), not
#: ``numbers.tex``.
SUITE_NUMBER_TABLES = (*SUITE_STATS_TABLES, "consilience")


def _count_quantities(per_crop: pd.DataFrame, tables: Mapping[str, pd.DataFrame],
                      manifest: Mapping[str, Any] | None = None) -> list[Quantity]:
    from sitegen.render.views import crop_provenance

    from sitegen.stats import (channel_concordance, flagged_per_group, spread_groups,
                               volumes_per_group)

    prep = per_crop["prep"].astype(str)
    origin = crop_provenance(per_crop, manifest or {})
    rho, n_rho = channel_concordance(per_crop)
    # A table that names no volume (one imported and never labelled from a catalog) leaves the
    # two counts out, and the methods text then says it in general words.
    volumes = volumes_per_group(per_crop) if "dataset" in per_crop.columns else None
    rows = [
        ("NCropsSynthetic", origin["synthetic"],
         "crops whose rows this store computed from synthetic phantom crops", None),
        ("NCropsElsewhere", origin["elsewhere"],
         "crops whose rows this store computed from sources outside the CellMap bucket", None),
        ("NCropsImported", origin["imported"],
         "per-crop rows the store holds without having computed them (e.g. the published table)",
         None),
        ("NCrops", len(per_crop), "crops in the per-crop table", "per_crop"),
        ("NCropsChemical", int((prep == PREP_CHEMICAL).sum()), "Chemical crops", None),
        ("NCropsHPF", int((prep == PREP_HPF).sum()), "Rapid HPF crops", None),
        ("NUngroupedCrops", int((per_crop["region_group"].astype(str).str.strip() == "").sum()),
         "crops in no region group (neither matched nor screened)", None),
        ("NMatchedRegionGroups", len(tables["sensitivity"]), "region groups with both preps",
         "sensitivity"),
        ("NOutlierCandidates", len(tables["outliers"]), "outlier candidates", "outliers"),
        ("NSensitivityChanged", int(tables["sensitivity"]["n_changed"].astype(bool).sum()),
         "region groups whose n changes when the candidates are excluded", None),
        ("NOutlierSpreadGroups", len(spread_groups(tables["outliers"])),
         "screened groups in which more than a third of the crops are candidates", None),
    ]
    # The group with the largest share flagged, for "at most 3 of its 6 crops".
    most = flagged_per_group(tables["outliers"]).head(1)
    rows += [
        ("OutlierMostFlagged", int(most["flagged"].sum()),
         "candidates in the group with the largest share of candidates (0: no candidate)", None),
        ("OutlierMostFlaggedN", int(most["group_n"].sum()),
         "crops in the group with the largest share of candidates (0: no candidate)", None)]
    if volumes is not None:
        rows += [
            ("NTissuePrepGroups", len(volumes), "(tissue, prep) groups", None),
            ("NTissuePrepGroupsOneVolume", int((volumes == 1).sum()),
             "(tissue, prep) groups whose crops all come from one FIB-SEM volume (dataset)", None)]
    return [*(_quantity(name, value, "count", what, "derived", count_of=count_of)
              for name, value, what, count_of in rows),
            _quantity("AbsHAbsDSpearman", rho, "delta",
                      "Spearman rank correlation across crops of the median |H| and median |d|",
                      "derived"),
            _quantity("AbsHAbsDSpearmanN", n_rho, "count",
                      "crops with both a median |H| and a median |d|", "derived")]


def _floor_quantities(per_crop: pd.DataFrame, params: Params) -> list[Quantity]:
    from sitegen.stats import gap_at_floor

    if "gap_p50_nm" not in per_crop.columns:  # no gap column: no crop has a median gap
        per_crop = per_crop.assign(gap_p50_nm=math.nan)
    table = gap_at_floor(per_crop, params.working_voxel_nm)
    return [_quantity("NCropsGapAtFloor", int(table["at_floor"].sum()), "count",
                      "crops whose median gap is exactly their grid's floor (one working voxel, or "
                      "a coarser crop's own smallest edge)", "derived"),
            _quantity("NCropsWithGap", int(table["n_with_gap"].sum()), "count",
                      "crops with a median gap", "derived")]


def _both_prep_quantities(per_crop: pd.DataFrame) -> list[Quantity]:
    """``<Tissue><Prep>NBothPreps`` and the medians ``...AbsHMedianBothPreps``,
    ``...AbsDMedianBothPreps`` and ``...GapMedianBothPreps``: a per-tissue row without the
    crops of its region groups imaged with one preparation only
    (:func:`sitegen.stats.overall_without_one_prep_groups`), for the tissues that have such a
    group, so that the text can say how far that group moves the row (Results says the same)."""
    from sitegen.stats import overall_without_one_prep_groups

    out = []
    for _, row in overall_without_one_prep_groups(per_crop).iterrows():
        if not row["n_crops"]:
            continue
        stem = macro_word(row["tissue"]) + _prep_word(row["prep"])
        label = (f"{row['tissue']} / {row['prep']} without its region groups imaged with one "
                 "preparation only")
        out.append(_quantity(f"{stem}NBothPreps", int(row["n_crops"]), "count",
                             f"{label}: crops", "derived"))
        for col in ("abs_curvature_p50_nm-1", "abs_deviation_p50_nm", "gap_p50_nm"):
            column = f"{col}_median"
            out.append(_quantity(f"{stem}{METRIC_WORDS[col]}MedianBothPreps", row[column],
                                 kind_of(column), f"{label}: median across crops of {col}",
                                 "derived"))
    return out


def _gap_count_quantities(per_crop: pd.DataFrame,
                          tables: Mapping[str, pd.DataFrame]) -> list[Quantity]:
    """``<group>GapN``: the crops of each row of the summary tables that have a median gap.

    A group's ``N`` counts its crops, but its g quartiles are taken over the crops with a
    finite median gap (a lone cell has none), so a manuscript quoting g beside n needs this
    count too (the site says it in words). Counted by :func:`sitegen.stats.gap_counts`, the
    outlier candidates left out for the ``NoOutliers`` tables as they are there."""
    from sitegen.stats import gap_counts

    candidates = set(tables["outliers"]["crop"].astype(str))
    out = []
    for table, suffix in (("overall", ""), ("overall_no_outliers", "NoOutliers"),
                          ("region_matched", ""), ("region_matched_no_outliers", "NoOutliers")):
        keys = list(TABLE_KEYS[table])
        counts = gap_counts(per_crop, keys, exclude=candidates if suffix else ())
        with_gap = {tuple(map(str, k)): int(n) for *k, n in
                    counts[[*keys, "n_with_gap"]].itertuples(index=False)}
        for _, row in tables[table].iterrows():
            stem = macro_word(row["tissue"])
            label = str(row["tissue"])
            if "region_group" in keys:
                stem += macro_word(row["region_group"])
                label += f" / {row['region_group']}"
            stem += _prep_word(row["prep"])
            label += f" / {row['prep']}{' (outlier candidates excluded)' if suffix else ''}"
            n = with_gap.get(tuple(str(row[k]) for k in keys), 0)
            out.append(_quantity(f"{stem}GapN{suffix}", n, "count",
                                 f"{label}: crops with a median gap (g's quartiles are over them)",
                                 "derived"))
    return out


#: The store tables :func:`collect_quantities` reads.
QUANTITY_TABLES = ("overall", "overall_no_outliers", "region_matched", "region_matched_no_outliers",
                   "outliers", "sensitivity", "effect_sizes")


def check_unique(quantities: Iterable[Quantity]) -> None:
    """Raise :class:`QuantityError` on an invalid or repeated macro name."""
    seen: dict[str, Quantity] = {}
    for q in quantities:
        if not _MACRO_RE.match(q.macro):
            raise QuantityError(f"macro name {q.macro!r} ({q.what}) is not letters only")
        if q.macro in seen:
            raise QuantityError(f"two quantities share the macro \\{q.macro}: "
                                f"{seen[q.macro].what!r} and {q.what!r} (rename a label)")
        seen[q.macro] = q


def collect_quantities(store: Store, params: Params, suite: SuiteParams | None = None, *,
                       prefix: str = "") -> tuple[Quantity, ...]:
    """Every named quantity of the store, the parameters and the SPEC constants, in a fixed order.

    Parameters
    ----------
    store : Store
        A store with its per-crop table and the tables of :data:`QUANTITY_TABLES`.
    params : Params
        The analysis parameters the text quotes (as ``quoted_config`` gives them: normally
        ``config.analysis``, the store's recorded values after a render-only build of an edited
        configuration).
    suite : SuiteParams, optional
        The wider suite's parameters the text quotes.
    prefix : str
        Letters put before every macro name (``[paper] macro_prefix``), so that a second
        generated set's numbers can be input beside the first's.

    Raises
    ------
    StoreError
        If a table is missing or malformed.
    QuantityError
        If two quantities get the same macro name.
    """
    tables = {name: store.read_table(name) for name in QUANTITY_TABLES}
    per_crop = store.read_per_crop()
    quantities = [
        *_count_quantities(per_crop, tables, store.read_manifest()),
        *_floor_quantities(per_crop, params),
        *_summary_quantities("overall", tables["overall"], ""),
        *_summary_quantities("overall_no_outliers", tables["overall_no_outliers"], "NoOutliers"),
        *_summary_quantities("region_matched", tables["region_matched"], ""),
        *_summary_quantities("region_matched_no_outliers", tables["region_matched_no_outliers"],
                             "NoOutliers"),
        *_gap_count_quantities(per_crop, tables),
        *_both_prep_quantities(per_crop),
        *_sensitivity_quantities(tables["sensitivity"]),
        *_effect_quantities(tables["effect_sizes"]),
        *guide_quantities(),
        *parameter_quantities(params),
        *suite_parameter_quantities(suite if suite is not None else SuiteParams()),
        *figure_quantities(store.read_manifest()),
    ]
    present = set(store.list_tables())
    for table, scope in SUITE_STATS_TABLES.items():
        if table in present:
            frame = store.read_table(table)
            crops_of = {metric: store.read_suite(f"{scope.lower()}_{metric}")
                        for metric in sorted(set(frame["metric"].astype(str)))}
            quantities += _suite_quantities(table, frame, crops_of, per_crop)
    if "consilience" in present:
        quantities += _consilience_quantities(store.read_table("consilience"))
    if prefix:
        quantities = [dataclasses.replace(q, macro=prefix + q.macro) for q in quantities]
    check_unique(quantities)
    return tuple(quantities)
