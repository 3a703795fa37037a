"""Lines for the user on stderr: the build's log and its short listings of crops."""

from __future__ import annotations

import contextlib
import os
import re
import sys

__all__ = ["log", "few", "warnings_logged", "warnings_since", "python_warnings_logged"]

#: A line of the log that warns: ``warning: ...``, or for one crop ``  crop1: warning: ...``.
#: Every warning of sitegen is logged so; ``build --strict`` counts them.
WARNING_LINE = re.compile(r"^\s*(?:[^\s:]+: )?warning: ")
_warnings: list[str] = []


def warnings_logged() -> int:
    """How many warnings this process has logged so far (:data:`WARNING_LINE`)."""
    return len(_warnings)


def warnings_since(count: int) -> list[str]:
    """The warning lines logged after the first ``count`` (a :func:`warnings_logged`)."""
    return _warnings[count:]


@contextlib.contextmanager
def python_warnings_logged():
    """Python's warnings (a library's, such as zarr's on a crop's metadata) as lines of the
    log, ``warning: UserWarning: ... (file.py:12)``, so that ``--strict`` counts them too. Each
    is shown once per place, as the warnings module does, within one ``with`` (a rebuild of
    ``serve`` shows it again)."""
    import warnings
    from pathlib import Path

    def show(message, category, filename, lineno, file=None, line=None):
        log(f"warning: {category.__name__}: {message} ({Path(filename).name}:{lineno})")

    with warnings.catch_warnings():
        warnings.showwarning = show
        yield


def few(names: list[str], n: int = 10) -> str:
    """The first ``n`` names, and how many more there are: 'a, b, ... (3 more)'."""
    return ", ".join(names[:n]) + (f", ... ({len(names) - n} more)" if len(names) > n else "")


def log(message: str) -> None:
    """One line of the log, on stderr, at once (a warning is counted, for ``--strict``)."""
    if WARNING_LINE.match(message):
        _warnings.append(message.strip())
    try:
        print(message, file=sys.stderr, flush=True)
    except BrokenPipeError:
        # The log's reader went away (`sitegen build 2>&1 | head`): the build goes on unlogged,
        # rather than stopping half-way through a crop.
        sys.stderr = open(os.devnull, "w")

