"""Ctrl-C and SIGTERM, kept even where a library swallows them.

A verb stops at Ctrl-C (exit 130) or SIGTERM (exit 143) at the point it has reached, every
write before it whole. Python raises the interruption wherever the main thread is, and some of
the field's libraries catch it there: trimesh imports its optional dependencies inside ``except
BaseException`` and raises the exception again only where the module is next used, which may be
never (measured: a Ctrl-C while ``trimesh.graph`` imported networkx, about 3 s into a build,
was caught, and the build ran to its end and exited 0). So the handler also remembers the
signal, and :func:`checkpoint`, called where a build passes from one step to the next (a crop's
result about to be stored, the tables, the site, the paper) and once more when the verb
returns, raises it again. A checkpoint with no signal received costs a global's read.
"""

from __future__ import annotations

import contextlib
import signal
import threading

__all__ = ["Terminated", "checkpoint", "stop_on_signals"]


class Terminated(KeyboardInterrupt):
    """A SIGTERM (a kill, a job scheduler's time limit): the run stops as at Ctrl-C, at the
    point it has reached, every write before it whole, and says so."""


#: The interruption received while the verb runs (KeyboardInterrupt or Terminated), or None.
_received: type[KeyboardInterrupt] | None = None


def _on_signal(signum, frame) -> None:
    global _received
    _received = Terminated if signum == signal.SIGTERM else KeyboardInterrupt
    raise _received


def checkpoint() -> None:
    """Raise the interruption received during this verb again, where a library caught it;
    nothing when none was."""
    if _received is not None:
        raise _received


@contextlib.contextmanager
def stop_on_signals():
    """While the verb runs, Ctrl-C raises KeyboardInterrupt and SIGTERM :class:`Terminated` in
    this process (by default a SIGTERM ended the run without a word, mid-write), and both are
    remembered for :func:`checkpoint` until the verb ends. The handlers before them come back
    after (main called from other code, a test); a worker process puts the defaults back
    (sitegen.build)."""
    global _received
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _received = None
    before = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        # Nor is this verb's interruption raised again by a later call of the library (a
        # test, a script that calls build() itself after an interrupted main).
        _received = None
        for s, handler in before.items():
            signal.signal(s, handler)
