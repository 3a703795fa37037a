"""Equations as MathML, converted at build time (no math CDN, no run-time JavaScript).

Authors write TeX in the Markdown pages: ``$$ ... $$`` for a displayed equation, ``\\( ... \\)``
for inline math. :func:`stash_math` swaps every equation for an inert placeholder *before* the
page passes through Jinja and Markdown (so neither touches a brace or an underscore of the TeX),
and :func:`restore_math` puts the MathML back afterwards. Conversion is by ``latex2mathml``;
browsers render MathML Core natively.
"""

from __future__ import annotations

import re
import secrets

from latex2mathml.converter import convert

__all__ = ["to_mathml", "stash_math", "stash_math_lines", "restore_math"]

_DISPLAY = re.compile(r"\$\$(.+?)\$\$", re.DOTALL)
_INLINE = re.compile(r"\\\((.+?)\\\)", re.DOTALL)


#: A bar (``|``, ``\lvert``, ``\rvert``; ``\|`` and ``\lVert`` for a norm) that latex2mathml
#: writes as a plain ``<mo>``. A browser spaces such an operator by its place in the row: one
#: inside the row counts as infix and gets a relation's space on both sides, so "1/|H|" read
#: "1 / | H|" and "|H| = r" "|H | = r". Absolute values and norms are fences, with no space.
_BAR = re.compile(r'<mo((?: stretchy="false")?)>(&#x0007C;|&#x02016;)</mo>')


def to_mathml(tex: str, *, display: bool = False) -> str:
    """Convert one TeX formula to a ``<math>`` element.

    Raises
    ------
    ValueError
        If ``latex2mathml`` cannot parse the formula; the message quotes it, so a typo in a page
        fails the build instead of showing raw TeX.
    """
    try:
        mathml = convert(tex.strip(), display="block" if display else "inline")
    except Exception as exc:  # latex2mathml raises several unrelated types for bad TeX
        raise ValueError(f"cannot convert TeX {tex.strip()!r} to MathML: {exc}") from None
    return _BAR.sub(r'<mo\1 lspace="0em" rspace="0em">\2</mo>', mathml)


def stash_math(text: str) -> tuple[str, dict[str, str]]:
    """Replace every equation of ``text`` by a placeholder; return the text and the MathML.

    Displayed equations become their own paragraph-level ``<div class="equation">``.
    """
    stashed, found, _ = stash_math_lines(text)
    return stashed, found


def _sub_lines(pattern: re.Pattern, text: str, repl) -> tuple[str, list[int]]:
    """``pattern.sub(repl, text)``, and for each line of the result the line of ``text`` it
    came from (0-based; the lines a replacement adds map to the line where it was made)."""
    out: list[str] = []
    mapping: list[int] = []
    line = 0      # the line of ``text`` at the current position
    at = 0

    def copy(stretch: str) -> None:
        nonlocal line
        out.append(stretch)
        for _ in range(stretch.count("\n")):
            mapping.append(line)
            line += 1

    for match in pattern.finditer(text):
        copy(text[at:match.start()])
        replacement = repl(match)
        out.append(replacement)
        mapping.extend([line] * replacement.count("\n"))
        line += match.group(0).count("\n")
        at = match.end()
    copy(text[at:])
    mapping.append(line)  # the last line, which no newline ends
    return "".join(out), mapping


def stash_math_lines(text: str) -> tuple[str, dict[str, str], list[int]]:
    """:func:`stash_math`, with the 0-based line of ``text`` each line of the result came from,
    so that an error on a line of the stashed text can be reported on the page's own line."""
    # A random tag: a page cannot contain it by accident, and Markdown leaves letters alone.
    tag = "MATHSTASH" + secrets.token_hex(4).upper()
    found: dict[str, str] = {}

    def keep(html: str) -> str:
        key = f"{tag}X{len(found)}X"
        found[key] = html
        return key

    shown = iter(range(1, 10**6))

    # A box that may scroll on a narrow screen: reachable by keyboard and named, each by its
    # number on the page (regions of one name would be landmarks a reader cannot tell apart).
    first, map1 = _sub_lines(_DISPLAY, text, lambda m: "\n\n" + keep(
        f'<div class="equation" role="region" tabindex="0" aria-label="Equation {next(shown)}">'
        f'{to_mathml(m.group(1), display=True)}</div>') + "\n\n")
    second, map2 = _sub_lines(_INLINE, first, lambda m: keep(to_mathml(m.group(1))))
    return second, found, [map1[i] for i in map2]


def restore_math(html: str, found: dict[str, str]) -> str:
    """Put the MathML of :func:`stash_math` back; a displayed one replaces its ``<p>`` wrapper."""
    for key, mathml in found.items():
        html = html.replace(f"<p>{key}</p>", mathml).replace(key, mathml)
    return html
