"""Spelling of a test-stand column header (thesis sec. 5.4): ``"Thrust (kgf)"`` -> name and unit.

Shared by the CSV source (:meth:`calibration.csvsource.Table.index` finds a column whatever the case
or the unit's spelling) and the readers (:mod:`calibration.readers`, which turn the unit into an SI
factor). Pure string functions, no I/O.
"""
from __future__ import annotations

import re

__all__ = ["normalise_unit", "split_header", "canonical_header"]


def normalise_unit(unit: str) -> str:
    """Canonical spelling of a unit: lower case, micro sign -> ``u``, no ``·*. -`` separators.

    >>> normalise_unit("N·m"), normalise_unit("µs"), normalise_unit("N.mm")
    ('nm', 'us', 'nmm')
    """
    u = unit.strip().replace("\u00b5", "u").replace("\u03bc", "u")
    u = u.lower()
    if u in ("rad/s", "1/s"):
        return u
    for ch in ("\u00b7", "\u22c5", "\u2219", "*", ".", " ", "-", "\u00d7", "x"):
        u = u.replace(ch, "")
    return u.replace("/", "")


_HEADER_RE = re.compile(r"^(?P<name>.*?)\s*[\(\[](?P<unit>[^\)\]]*)[\)\]]\s*$")


def split_header(header: str) -> tuple[str, str | None]:
    """``"Thrust (kgf)" -> ("Thrust", "kgf")``; a header without a unit gives ``(header, None)``."""
    m = _HEADER_RE.match(header.strip())
    if not m:
        return header.strip(), None
    return m.group("name").strip(), m.group("unit").strip()


def canonical_header(header: str) -> str:
    """Header compared case- and unit-spelling-insensitively (``'Thrust (N)' == 'thrust (n)'``)."""
    name, unit = split_header(header)
    key = " ".join(name.lower().split())
    return f"{key}|{normalise_unit(unit)}" if unit is not None else key
