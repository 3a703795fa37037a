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

__all__ = ["to_mathml", "stash_math", "restore_math"]

_DISPLAY = re.compile(r"\$\$(.+?)\$\$", re.DOTALL)
_INLINE = re.compile(r"\\\((.+?)\\\)", re.DOTALL)


def to_mathml(tex: str, *, display: bool = False) -> str:
    """Convert one TeX formula to a ``<math>`` element.

    Raises
    ------
    ValueError
        If ``latex2mathml`` cannot parse the formula; the message quotes it, so a typo in a page
        fails the build instead of showing raw TeX.
    """
    try:
        return convert(tex.strip(), display="block" if display else "inline")
    except Exception as exc:  # latex2mathml raises several unrelated types for bad TeX
        raise ValueError(f"cannot convert TeX {tex.strip()!r} to MathML: {exc}") from None


def stash_math(text: str) -> tuple[str, dict[str, str]]:
    """Replace every equation of ``text`` by a placeholder; return the text and the MathML.

    Displayed equations become their own paragraph-level ``<div class="equation">``.
    """
    # A random tag: a page cannot contain it by accident, and Markdown leaves letters alone.
    tag = "MATHSTASH" + secrets.token_hex(4).upper()
    found: dict[str, str] = {}

    def keep(html: str) -> str:
        key = f"{tag}X{len(found)}X"
        found[key] = html
        return key

    text = _DISPLAY.sub(lambda m: "\n\n" + keep(
        f'<div class="equation">{to_mathml(m.group(1), display=True)}</div>') + "\n\n", text)
    text = _INLINE.sub(lambda m: keep(to_mathml(m.group(1))), text)
    return text, found


def restore_math(html: str, found: dict[str, str]) -> str:
    """Put the MathML of :func:`stash_math` back; a displayed one replaces its ``<p>`` wrapper."""
    for key, mathml in found.items():
        html = html.replace(f"<p>{key}</p>", mathml).replace(key, mathml)
    return html
