"""The paper compiled: latexmk on the wrapper against the generated files, and whether a PDF
is stale.

:func:`compile_pdf` runs ``latexmk`` (pdfLaTeX, LuaLaTeX or XeLaTeX) on ``paper/wrapper.tex``,
which inputs the generated ``numbers.tex`` and the methods section
``paper/methods_membrane_topology.tex``; the generated folder is passed to it as the macro
``\\SitegenGenerated``, so one wrapper serves any generated folder. The PDF and TeX's own files
are written into the generated folder, with a record of the files the compile read (their
SHA-256), by which :func:`pdf_staleness` tells a PDF of older numbers from a current one.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from pathlib import Path

from sitegen.render.paper import NUMBERS_FILE, SUITE_NUMBERS_FILE, TABLE_FILES, PaperError
from sitegen.render.quantities import and_list
from sitegen.store import atomic_writer

__all__ = ["compile_pdf", "compiled_warnings", "pdf_staleness", "latex_log_problems",
           "latex_log_warnings",
           "ENGINES", "WRAPPER", "PAPER_DIR",
           "PDF_FILE", "PDF_INPUTS_FILE"]

#: The document latexmk compiles, in the paper folder.
WRAPPER = "wrapper.tex"
#: What :func:`compile_pdf` writes into the generated folder: the PDF, and the record of the
#: files it was compiled from (each file's SHA-256), by which :func:`pdf_staleness` tells a PDF
#: of older numbers from a current one.
PDF_FILE = "wrapper.pdf"
PDF_INPUTS_FILE = "wrapper.inputs.json"
#: The repository's paper/ folder (wrapper and methods section), next to the package.
PAPER_DIR = Path(__file__).resolve().parents[2] / "paper"


_TEX_PACKAGES = ("texlive-latex-recommended texlive-latex-extra texlive-science lmodern latexmk "
                 "texlive-luatex")


#: A reference or citation still undefined after latexmk's last pass: the PDF prints "??".
_UNDEFINED_REF = re.compile(r"LaTeX Warning: (Reference|Citation) .* undefined")


def _is_problem(line: str) -> bool:
    """Whether a log line is one of :func:`latex_log_problems`'."""
    return (line.startswith("! ") or "Undefined control sequence" in line
            or "Float too large for page" in line or bool(_UNDEFINED_REF.search(line)))


def latex_log_problems(log_text: str) -> list[str]:
    """Error lines of a LaTeX log ('! ...', undefined control sequences), floats too large for
    their page (LaTeX then prints them cut, losing rows) and references or citations left
    undefined (printed "??"), each with the next line."""
    lines = log_text.splitlines()
    problems = []
    for i, line in enumerate(lines):
        if _is_problem(line):
            context = lines[i + 1].strip() if i + 1 < len(lines) else ""
            problems.append(f"{line.strip()} {context}".strip())
    return problems


#: What TeX warns of on the page itself (a problem of :func:`latex_log_problems` excepted): a
#: line or table into the margin, a glyph the font lacks (left out of the PDF), a font
#: substituted, and LaTeX's and the packages' own warnings. Underfull boxes (loose spacing) are
#: left out: TeX reports them by the dozen in any narrow column, and nothing is lost.
_WARNING = re.compile(r"^(Overfull \\[hv]box|Missing character:|LaTeX (?:\w+ )?Warning:"
                      r"|Package [\w-]+ Warning:|Class [\w-]+ Warning:)")


#: A request to run again, which latexmk answers itself (LaTeX's "Label(s) may have changed.
#: Rerun", rerunfilecheck's "Rerun to get outlines right", biblatex's "Please (re)run Biber").
_RERUN = re.compile(r"Rerun to get|may have changed\. Rerun|Please \(re\)run|Please rerun")


def compiled_warnings(pdf: Path | str) -> list[str]:
    """:func:`latex_log_warnings` of the log beside a PDF :func:`compile_pdf` wrote (none
    where there is no log)."""
    log = Path(pdf).with_suffix(".log")
    return latex_log_warnings(log.read_text(encoding="utf-8", errors="replace")
                              if log.is_file() else "")


def latex_log_warnings(log_text: str) -> list[str]:
    """The warnings of a LaTeX log's run (:data:`_WARNING`), each on one line with the file it
    is about where the log says it (the innermost file open when TeX wrote it, as the log's
    parentheses nest them): ``methods.tex: Overfull \\hbox (3.1pt too wide) in paragraph at
    lines 40--42``. The log must be written with long lines (``max_print_line``, as
    :func:`compile_pdf` does), or a file name broken across two lines is lost.

    A rerun request ("Label(s) may have changed") is not one: latexmk reruns until it is gone.
    """
    lines = log_text.splitlines()
    files: list[str] = []
    warnings = []
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("Underfull"):   # not reported, but its contents are not read either
            i += 1
            while i < len(lines) and lines[i].strip():
                i += 1
            continue
        if _WARNING.match(line) and not _is_problem(line):
            # Continuation lines: a package's begin with its name in parentheses, LaTeX's with
            # spaces; a box's with its contents (up to an empty line), which are not read for
            # parentheses (the paragraph's own text may hold one alone).
            text = line.strip()
            box = line.startswith("Overfull")
            i += 1
            while not box and i < len(lines) and re.match(r"\([\w-]+\) | +\S", lines[i]):
                text += " " + re.sub(r"^\([\w-]+\)\s*", "", lines[i].strip())
                i += 1
            while box and i < len(lines) and lines[i].strip():
                i += 1
            if _RERUN.search(text):   # latexmk reruns (or runs BibTeX/Biber) until it is gone
                continue
            where = next((f for f in reversed(files) if re.search(r"\.\w+$", f)), None)
            warnings.append(f"{_short(where)}: {text}" if where else text)
            continue
        for token in re.finditer(r"\(([^\s()]*)|\)", line):
            if token.group(0) == ")":
                if files:
                    files.pop()
            else:
                files.append(token.group(1))
        i += 1
    return warnings


def _short(name: str) -> str:
    """A file of the log as the user knows it: the project's by its name, TeX's own whole."""
    return name[2:] if name.startswith("./") else Path(name).name if "/texmf" not in name \
        else name


#: The TeX engines :func:`compile_pdf` drives, as latexmk's option for each.
ENGINES = {"pdflatex": "-pdf", "lualatex": "-lualatex", "xelatex": "-xelatex"}


def compile_pdf(out_dir: Path | str, *, paper_dir: Path | str | None = None,
                timeout_s: float = 120.0, engine: str = "pdflatex") -> Path:
    """Compile ``paper_dir/wrapper.tex`` with latexmk against the generated ``out_dir``.

    Parameters
    ----------
    out_dir : path-like
        The generated folder (``numbers.tex``, tables). The PDF, log and auxiliary files are
        written there too, so the source folder stays clean. The absolute path must not contain
        spaces or LaTeX specials (``% # ~ \\``): TeX reads it as a file name.
    paper_dir : path-like, optional
        The folder holding ``wrapper.tex`` and the methods section; default: ``out_dir``'s parent
        when it holds a wrapper, else the repository's ``paper/``.
    timeout_s : float
        Wall-clock limit of the compile.
    engine : str
        ``pdflatex`` (default), ``lualatex`` or ``xelatex`` (the wrapper loads fontspec under the
        last two).

    Returns
    -------
    Path
        ``<out_dir>/wrapper.pdf``.

    Raises
    ------
    PaperError
        If latexmk is not installed, the generated files are missing, or the compile fails or
        leaves an error or undefined control sequence in the log (the lines are quoted).
    """
    if engine not in ENGINES:
        raise PaperError(f"unknown TeX engine {engine!r} (one of {', '.join(ENGINES)})")
    out = Path(out_dir).resolve()
    if paper_dir is None:
        paper_dir = out.parent if (out.parent / WRAPPER).is_file() else PAPER_DIR
    paper = Path(paper_dir).resolve()
    latexmk = shutil.which("latexmk")
    if latexmk is None:
        raise PaperError("latexmk not found: the PDF needs TeX (Debian: apt-get install "
                         f"{_TEX_PACKAGES}); the .tex files in {out} are written all the same")
    if not (paper / WRAPPER).is_file():
        raise PaperError(f"{paper / WRAPPER}: file not found")
    if not (out / NUMBERS_FILE).is_file():
        raise PaperError(f"{out / NUMBERS_FILE}: file not found (run `sitegen paper` first)")
    if re.search(r"[\s%#~\\{}$&^]", str(out)):
        raise PaperError(f"{out}: the generated folder's path holds a space or a LaTeX special "
                         "character, which TeX cannot take as a file name; use another folder")
    # -g: compile whatever latexmk's database says; after an interrupted compile it would
    # otherwise record the killed run as an error and refuse ("Nothing to do") until its
    # database was removed by hand.
    # A compile that fails leaves the last record, of another PDF's inputs, which then no longer
    # match: the record is rewritten only when this compile succeeds.
    command = [latexmk, ENGINES[engine], "-g", "-recorder", "-interaction=nonstopmode",
               "-halt-on-error", "-file-line-error",
               f"-outdir={out}", rf"-usepretex=\def\SitegenGenerated{{{out}/}}", WRAPPER]
    try:
        # TeX writes its messages in the font's encoding, not UTF-8 (a T1 name in an overfull
        # box's message is one byte per letter): read them with replacement characters.
        result = subprocess.run(command, cwd=paper, capture_output=True, text=True,
                                encoding="utf-8", errors="replace",
                                timeout=timeout_s, env={**os.environ, "max_print_line": "1000"})
    except subprocess.TimeoutExpired:
        raise PaperError(f"latexmk on {paper / WRAPPER} ran past {timeout_s:g} s") from None
    log = out / "wrapper.log"
    problems = latex_log_problems(log.read_text(encoding="utf-8", errors="replace")) \
        if log.is_file() else []
    if result.returncode != 0 or problems:
        detail = "; ".join(problems[:5]) or (result.stdout + result.stderr).strip()[-800:]
        raise PaperError(f"latexmk {ENGINES[engine]} {paper / WRAPPER} failed (exit {result.returncode}), "
                         f"see {log}: {detail}")
    files = _compile_inputs(out, paper)
    record = {"paper_dir": str(paper), "paper_from_out": os.path.relpath(paper, out),
              "files": files}
    with atomic_writer(out / PDF_INPUTS_FILE, mode="w") as handle:
        json.dump(record, handle, indent=1, sort_keys=True)
        handle.write("\n")
    return out / PDF_FILE


def _sha256(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


def _compile_inputs(out: Path, paper: Path) -> dict[str, str]:
    """The project's files the compile read, by absolute path, with their SHA-256: what TeX's
    recorder (``wrapper.fls``) lists as read from the generated folder or the paper folder (the
    numbers, the tables, the wrapper and the methods section, whatever they input), less what
    the compile itself wrote (the .aux), and, where the document read a BibTeX .bbl, the paper
    folder's .bib files, which BibTeX read for it."""
    fls = out / "wrapper.fls"
    read: set[Path] = set()
    written: set[Path] = set()
    pwd = paper
    lines = fls.read_text(encoding="utf-8", errors="replace").splitlines() \
        if fls.is_file() else []
    for line in lines:
        kind, _, name = line.partition(" ")
        if kind == "PWD":
            pwd = Path(name)
        elif kind in ("INPUT", "OUTPUT"):
            (read if kind == "INPUT" else written).add((pwd / name).resolve())
    if any(p.suffix == ".bbl" for p in read):   # BibTeX made the bibliography from these
        read |= set(paper.glob("*.bib"))
    if not lines:   # no recorder's list: the files sitegen writes and the paper folder's sources
        read |= {out / name for name in (NUMBERS_FILE, SUITE_NUMBERS_FILE, *TABLE_FILES.values())}
        read |= set(paper.glob("*.tex"))
    # By the folder each lies in and the path from it ("out/numbers.tex", "paper/wrapper.tex"),
    # so that a project moved or cloned whole keeps a current PDF current.
    files = {}
    for p in sorted(read - written):
        for key, root in (("out", out), ("paper", paper)):
            if p.is_file() and p.is_relative_to(root):
                files[f"{key}/{p.relative_to(root).as_posix()}"] = _sha256(p)
                break
    return files


def pdf_staleness(out_dir: Path | str) -> str | None:
    """Why ``out_dir``'s compiled PDF does not show the files it was compiled from as they
    stand (the numbers of a later render, an edited methods section), or None where it does or
    where there is no PDF. :func:`compile_pdf` records those files; a PDF without the record
    (compiled by hand) cannot be vouched for, and says so."""
    out = Path(out_dir)
    if not (out / PDF_FILE).is_file():
        return None
    try:
        record = json.loads((out / PDF_INPUTS_FILE).read_text(encoding="utf-8"))
        files = record["files"]
        if not isinstance(files, dict) or not files:
            raise ValueError("no files")
        # The paper folder as seen from the generated one (a project moved whole), else where
        # it was (sitegen's own paper/, for a project elsewhere).
        seen_from = [out / record["paper_from_out"], Path(record["paper_dir"])]
        roots = {"out": out, "paper": next((p for p in seen_from if p.is_dir()), seen_from[0])}
        paths = {}
        for key in files:
            root, name = key.split("/", 1)
            paths[key] = roots[root] / name
    except (OSError, ValueError, KeyError, TypeError):
        return (f"has no readable record of what it was compiled from ({PDF_INPUTS_FILE}), so it "
                "may show other numbers than the .tex files beside it")
    missing = [p.name for key, p in paths.items() if not p.is_file()]
    changed = [p.name for key, p in paths.items()
               if p.is_file() and _sha256(p) != files[key]]
    if not missing and not changed:
        return None

    def few(names: list[str]) -> str:
        return and_list(names[:4] + ([f"{len(names) - 4} more"] if len(names) > 4 else []))

    said = []
    if changed:
        said.append(f"was compiled from another version of {few(changed)}")
    if missing:
        said.append(f"was compiled from {few(missing)}, no longer there")
    return "; it ".join(said)

