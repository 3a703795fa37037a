"""LaTeX escaping of free text (catalog anatomy, tissue and region names) for the paper.

Every text that comes from a catalog or a store's label column passes through :func:`escape_latex`
before it reaches a ``.tex`` file, so that a region called ``PCT S1 & S2 (50% brush_border)`` prints
as written instead of breaking the compile. The tables' numbers pass through it too, harmlessly:
:func:`sitegen.render.format.fmt` writes digits, '.', '-', 'n/a', 'inf', '<0.001' and lists in
words ("30, 60 and 120").

The replacements assume the T1 font encoding under pdfLaTeX (``\\usepackage[T1]{fontenc}``, which
the wrapper and any modern manuscript load) or the Unicode one of fontspec under LuaLaTeX and
XeLaTeX, where ``<``, ``>`` and ``|`` print as themselves; under the old OT1 encoding they would
print as other glyphs. The non-ASCII signs sitegen's own labels use (``µ``, ``²``, ``³``) and a few
a catalog may hold are written as text commands (:data:`LATEX_TEXT_SIGNS`), which print the same
under every engine; under LuaLaTeX with T1 (a manuscript that kept pdfLaTeX's font set-up) the raw
characters would print as other T1 glyphs (``µm³`` as ``ţmş``). Any other non-ASCII character is
written as it is (UTF-8).
"""

from __future__ import annotations

__all__ = ["escape_latex", "LATEX_SPECIALS", "LATEX_TEXT_SIGNS"]

#: Each LaTeX special character and what is written instead. The braces after the text commands
#: end the control word, so ``\textasciitilde{}a`` never reads as a longer command name and a
#: following space is kept.
LATEX_SPECIALS: dict[str, str] = {
    "\\": r"\textbackslash{}",
    "{": r"\{",
    "}": r"\}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
}

#: Non-ASCII signs written as text commands that print them under pdfLaTeX (T1) and
#: LuaLaTeX / XeLaTeX (fontspec) alike.
LATEX_TEXT_SIGNS: dict[str, str] = {
    "\u00b5": r"\textmu{}",            # micro sign (µm)
    "\u03bc": r"\textmu{}",            # Greek small mu, often typed for it
    "\u00b2": r"\textsuperscript{2}",
    "\u00b3": r"\textsuperscript{3}",
    "\u00b1": r"\textpm{}",
    "\u00d7": r"\texttimes{}",
    "\u00b0": r"\textdegree{}",
    "\u2013": r"\textendash{}",
    "\u2014": r"\textemdash{}",
}


def escape_latex(text: str) -> str:
    """Return ``text`` as LaTeX source that typesets exactly ``text``.

    Parameters
    ----------
    text : str
        Free text, e.g. a catalog's anatomy field. Line breaks and tabs become single spaces (a
        blank line would start a new paragraph inside a table cell).

    Returns
    -------
    str
        The text with each of ``\\ { } & % $ # _ ~ ^`` replaced as in :data:`LATEX_SPECIALS`, and
        the signs of :data:`LATEX_TEXT_SIGNS` by their text commands.

    Examples
    --------
    >>> escape_latex("50% of a_b & {c}")
    '50\\\\% of a\\\\_b \\\\& \\\\{c\\\\}'
    """
    if not isinstance(text, str):
        raise TypeError(f"escape_latex needs a str, got {type(text).__name__}")
    # One pass character by character: replacing in sequence would escape the backslashes and
    # braces that earlier replacements wrote.
    out = []
    for char in text:
        if char in "\r\n\t":
            char = " "
        out.append(LATEX_SPECIALS.get(char) or LATEX_TEXT_SIGNS.get(char, char))
    return "".join(out)
