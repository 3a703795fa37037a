"""LaTeX escaping of catalog texts (sitegen.latex), one special character at a time."""

from __future__ import annotations

import pytest

from sitegen.latex import LATEX_SPECIALS, escape_latex


@pytest.mark.parametrize("char, expected", [
    ("&", r"\&"),
    ("%", r"\%"),
    ("_", r"\_"),
    ("#", r"\#"),
    ("$", r"\$"),
    ("{", r"\{"),
    ("}", r"\}"),
    ("\\", r"\textbackslash{}"),
    ("~", r"\textasciitilde{}"),
    ("^", r"\textasciicircum{}"),
])
def test_each_special_character(char, expected):
    assert escape_latex(char) == expected
    # Inside a word too: the replacement must not swallow or merge with its neighbours.
    assert escape_latex(f"a{char}b") == f"a{expected}b"


def test_every_special_character_is_covered():
    # The list, plus ~ and ^ which LaTeX also treats specially.
    assert set(LATEX_SPECIALS) == set("&%_#${}\\~^")


def test_backslash_and_braces_are_escaped_once():
    # A sequential str.replace would escape the braces of '\textbackslash{}' a second time.
    assert escape_latex("\\{}") == r"\textbackslash{}\{\}"


def test_plain_text_is_unchanged():
    text = "Hepatocyte lateral (PCT S1/S2) - zone 3, <ok> |a| 'q' \"dq\""
    assert escape_latex(text) == text


def test_line_breaks_become_spaces():
    # A blank line inside a table cell would start a paragraph and break the tabular.
    assert escape_latex("a\n\nb\tc\r") == "a  b c "


def test_non_text_is_refused():
    with pytest.raises(TypeError, match="needs a str"):
        escape_latex(3.5)


@pytest.mark.parametrize("char, expected", [
    ("\u00b5", r"\textmu{}"), ("\u03bc", r"\textmu{}"), ("\u00b2", r"\textsuperscript{2}"),
    ("\u00b3", r"\textsuperscript{3}"), ("\u00b1", r"\textpm{}"), ("\u00d7", r"\texttimes{}"),
    ("\u00b0", r"\textdegree{}"), ("\u2013", r"\textendash{}"), ("\u2014", r"\textemdash{}"),
])
def test_non_ascii_signs_become_text_commands(char, expected):
    """Under LuaLaTeX with T1 fonts a raw µ or ³ prints as another T1 glyph (µm³ as ţmş): the
    signs sitegen's labels use, and a few a catalog may hold, are written as text commands,
    which every engine prints right (test_paper_render compiles them with both)."""
    assert escape_latex(f"a{char}b") == f"a{expected}b"


def test_other_non_ascii_text_is_kept_as_utf8():
    assert escape_latex("Kupffer-Zelle, périportal") == "Kupffer-Zelle, périportal"
