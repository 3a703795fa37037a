"""Field-by-field differences between a recorded parameter record and the current one.

A manifest entry records what a crop's results were computed from (the source's identity, the
``[analysis]`` and ``[suite]`` parameters). Both ``sitegen check`` (which names each difference)
and ``sitegen build`` (whose log says why a crop runs again) compare such a record with what the
catalog and the configuration give now, the same way: here.
"""

from __future__ import annotations

import json
from typing import Any, Mapping

__all__ = ["ABSENT_JSON", "field_differences"]

ABSENT = "<absent>"
#: How :func:`field_differences` writes the side of a field that one record lacks.
ABSENT_JSON = json.dumps(ABSENT)


def _flat(value: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(value, Mapping):
        out: dict[str, Any] = {}
        for k, v in value.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    # A tuple of the configuration is a list once recorded in JSON: the same value.
    return {prefix.rstrip("."): list(value) if isinstance(value, tuple) else value}


def field_differences(recorded: Any, current: Any, prefix: str) -> list[tuple[str, str, str]]:
    """(field, recorded, current) for each field where two (nested) records differ, as JSON
    text (``"<absent>"`` where one record lacks the field)."""
    then, now = _flat(recorded, prefix), _flat(current, prefix)
    out = []
    for name in sorted(set(then) | set(now)):
        if then.get(name, ABSENT) != now.get(name, ABSENT):
            out.append((name, json.dumps(then.get(name, ABSENT)),
                        json.dumps(now.get(name, ABSENT))))
    return out
