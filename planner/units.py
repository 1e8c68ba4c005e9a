"""Length units: the one table of unit names a part may declare, and their size.

Every part of visplan that converts lengths (the GLB export, the robot programs, the depth
of field of a viewpoint, the API's check of an upload's ``units``) reads this table, so a
unit name means the same everywhere. Names are matched after ``strip().lower()``. A part
without units, or with a name not in the table, is taken to be in millimetres (CAD
programs' usual default), and :func:`metres_per_unit` says so in its note.
"""

from __future__ import annotations

#: metres per unit, for the unit names a part may declare (lower case)
METRES_PER_UNIT: dict[str, float] = {
    "m": 1.0, "meter": 1.0, "meters": 1.0, "metre": 1.0, "metres": 1.0,
    "mm": 1e-3, "millimeter": 1e-3, "millimeters": 1e-3, "millimetre": 1e-3, "millimetres": 1e-3,
    "cm": 1e-2, "centimeter": 1e-2, "centimeters": 1e-2,
    "in": 0.0254, "inch": 0.0254, "inches": 0.0254,
    "ft": 0.3048, "foot": 0.3048, "feet": 0.3048,
    "um": 1e-6, "micron": 1e-6, "microns": 1e-6,
}

#: the unit assumed for a part that declares none (or one not in the table)
DEFAULT_UNIT = "mm"


def unit_key(units: str | None) -> str | None:
    """The table's name for ``units`` (stripped, lower case), or None when it has none."""
    if not units:
        return None
    key = str(units).strip().lower()
    return key if key in METRES_PER_UNIT else None


def metres_per_unit(units: str | None) -> tuple[float, str]:
    """Length of one part unit in metres, and a note on how it was decided (the declared
    unit, or the millimetre assumption for a missing or unknown one)."""
    key = unit_key(units)
    if key is not None:
        return METRES_PER_UNIT[key], f"part units {units!r}"
    return METRES_PER_UNIT[DEFAULT_UNIT], (
        f"part units {'unknown' if not units else repr(units)}: assumed millimetres")


def unit_mm_of(units: str | None) -> float:
    """Length of one part unit in millimetres (missing or unknown units: 1, millimetres)."""
    return 1e3 * metres_per_unit(units)[0]
