"""Lines for the user on stderr: the build's log and its short listings of crops."""

from __future__ import annotations

import os
import re
import sys

__all__ = ["log", "few", "warnings_logged"]

#: A line of the log that warns: ``warning: ...``, or for one crop ``  crop1: warning: ...``.
#: Every warning of sitegen is logged so; ``build --strict`` counts them.
WARNING_LINE = re.compile(r"^\s*(?:[^\s:]+: )?warning: ")
_warned = 0


def warnings_logged() -> int:
    """How many warnings this process has logged so far (:data:`WARNING_LINE`)."""
    return _warned


def few(names: list[str], n: int = 10) -> str:
    """The first ``n`` names, and how many more there are: 'a, b, ... (3 more)'."""
    return ", ".join(names[:n]) + (f", ... ({len(names) - n} more)" if len(names) > n else "")


def log(message: str) -> None:
    """One line of the log, on stderr, at once (a warning is counted, for ``--strict``)."""
    global _warned
    if WARNING_LINE.match(message):
        _warned += 1
    try:
        print(message, file=sys.stderr, flush=True)
    except BrokenPipeError:
        # The log's reader went away (`sitegen build 2>&1 | head`): the build goes on unlogged,
        # rather than stopping half-way through a crop.
        sys.stderr = open(os.devnull, "w")

