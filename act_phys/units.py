"""Axis and unit conversion into act-phys's world: Z-up, metres.

Importers call :func:`guess_scale` on the source's rest height when the user gives no
``scale``, and record what they applied in :class:`act_phys.skeleton.SourceInfo`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["UNITS", "Y_UP_TO_Z_UP", "Z_UP_TO_Y_UP", "guess_scale", "unit_name"]

#: Rotation taking Y-up coordinates to Z-up: +90° about X, so (x, y, z) → (x, -z, y).
#: Y-up's forward (+Z) becomes -Y.
Y_UP_TO_Z_UP: NDArray[np.float64] = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
Z_UP_TO_Y_UP: NDArray[np.float64] = Y_UP_TO_Z_UP.T.copy()

#: Known source units, metres per unit. "cmu" is the CMU ASF/AMC length unit
#: (1/0.45 inch) that CMU's BVH conversions keep.
UNITS: dict[str, float] = {
    "m": 1.0,
    "dm": 0.1,
    "cm": 0.01,
    "mm": 0.001,
    "in": 0.0254,
    "cmu": 0.0254 / 0.45,
    "ft": 0.3048,
}

Y_UP_TO_Z_UP.setflags(write=False)
Z_UP_TO_Y_UP.setflags(write=False)


def unit_name(scale: float) -> str:
    """Name of the known unit matching ``scale`` (metres per unit), or ``"custom"``."""
    for name, s in UNITS.items():
        if abs(s - scale) <= 1e-9 * max(s, scale):
            return name
    return "custom"


def guess_scale(
    height: float, *, names: tuple[str, ...] = (), candidates: tuple[str, ...] | None = None
) -> tuple[float, str]:
    """Guess metres-per-unit from a rest height given in source units.

    Takes the first of metres, centimetres and millimetres (the units DCC tools and
    capture systems export in, in that order of likelihood) that puts the height
    between 0.1 m and 10 m — the range of animated characters from a small bird to a
    dragon — and otherwise the unit that brings it closest to 1 m in log scale. Inches
    are never guessed: a 40 cm fox in centimetres would pass for 1 m in inches. A
    skeleton with CMU's joint names (``LHipJoint``, ``LowerBack``) and a height between
    20 and 60 units is taken to be in CMU units (1/0.45 inch). Returns
    ``(scale, unit_name)``; callers must let the user override it.
    """
    if not np.isfinite(height) or height <= 0:
        return 1.0, "m"
    name_set = set(names)
    if {"LHipJoint", "LowerBack"} <= name_set and 20.0 <= height <= 60.0:
        return UNITS["cmu"], "cmu"
    pool = candidates or ("m", "cm", "mm")
    for u in pool:
        if 0.1 <= height * UNITS[u] <= 10.0:
            return UNITS[u], u
    best = min(pool, key=lambda u: abs(np.log(height * UNITS[u])))
    return UNITS[best], best
