"""Build options: every choice :func:`mjcf.build` makes that a user may want to change.

All lengths that depend on the character's size are given relative to its scale
(:attr:`act_phys.Skeleton.scale`, m), so one set of defaults serves a 20 cm bird and a
5 m dragon.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from act_phys.errors import InputError

if TYPE_CHECKING:
    from mjcf.limits import JointLimits

__all__ = ["GEOMETRIES", "JOINT_TYPES", "TRANSLATIONS", "BuildOptions"]

JOINT_TYPES = ("ball", "hinge3")
GEOMETRIES = ("capsule", "hull")
TRANSLATIONS = ("auto", "none")


def _positive(name: str, value: Any, *, allow_zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number, got {value!r}") from None
    ok = math.isfinite(v) and (v >= 0 if allow_zero else v > 0)
    if not ok:
        raise InputError(
            f"{name} must be {'>= 0' if allow_zero else '> 0'} and finite, got {value}"
        )
    return v


@dataclass(frozen=True)
class BuildOptions:
    """How :func:`mjcf.build` turns a skeleton into a MuJoCo model.

    Parameters
    ----------
    joint_type : "ball" or "hinge3"
        One ball joint per non-root joint, or three hinges about the body's local axes
        in the joint's Euler order (``skeleton.rotation_orders``, ``"ZXY"`` by default).
    geometry : "capsule" or "hull"
        Capsules along bones, or one convex hull per bone from the mesh vertices it
        dominates (needs a skinned mesh; bones with too few vertices fall back to
        capsules).
    limits : "auto", "none", a path to a limits TOML file, or a ``mjcf.limits.JointLimits``
        Joint ranges: inferred from the reference motions (``"auto"``; joints stay free
        when there are none), none, per-joint overrides merged onto inferred ones, or
        given limits.
    density : float
        kg/m³ of every geom (default water, 1000).
    total_mass : float, optional
        kg; when given, every density is rescaled so the body weighs this much.
    contact_bodies : sequence of str, optional
        Joint (or body) names that carry ground contact, replacing the detection.
    actuators : bool
        Add position actuators on every rotation and slide dof (gains scaled by the
        mass each joint moves; see :mod:`mjcf.actuators`).
    hull_max_faces : int
        Face cap of each convex hull (>= 8).
    translations : "auto" or "none"
        ``"auto"``: joints whose local translation varies in the reference motions by
        more than ``translation_tol`` get three slide joints; ``"none"``: never.
    translation_tol : float
        Threshold of ``"auto"``, relative to the character's scale. 0 puts slides on
        every joint whose translation varies at all (exact FK for any clip).
    floor : bool
        Add a floor plane at z = 0.
    radius_percentile : float
        Percentile of the distances of a bone's dominated vertices to the capsule's
        axis (fitted to the vertices; the bone segment for bones with few vertices)
        that becomes the capsule radius (robust to stray vertices).
    skin_floor : bool
        With a skinned mesh: keep every geom from reaching below its body's lowest
        skinned vertex by more than ``skin_floor_tolerance`` wherever it comes near the
        floor, in the rest pose and the reference motions (capsules are moved or
        thinned; see :func:`mjcf.geometry.fit_to_skin`).
    skin_floor_tolerance : float
        That tolerance, relative to the character's scale.
    exclude_reference_overlaps : bool
        Also exclude the body pairs that are in contact in any frame of the reference
        motions (ground truth says they may touch; :func:`mjcf.collision.reference_overlaps`).
    """

    joint_type: str = "ball"
    geometry: str = "capsule"
    limits: str | os.PathLike[str] | JointLimits | None = "auto"
    density: float = 1000.0
    total_mass: float | None = None
    contact_bodies: Sequence[str] | None = None
    actuators: bool = False
    hull_max_faces: int = 64
    translations: str = "auto"
    translation_tol: float = 1e-4
    floor: bool = True
    radius_percentile: float = 90.0
    skin_floor: bool = True
    skin_floor_tolerance: float = 0.005
    exclude_reference_overlaps: bool = True

    def __post_init__(self) -> None:
        if self.joint_type not in JOINT_TYPES:
            raise InputError(f"joint_type must be one of {JOINT_TYPES}, got {self.joint_type!r}")
        if self.geometry not in GEOMETRIES:
            raise InputError(f"geometry must be one of {GEOMETRIES}, got {self.geometry!r}")
        if self.translations not in TRANSLATIONS:
            raise InputError(
                f"translations must be one of {TRANSLATIONS}, got {self.translations!r}"
            )
        lim = self.limits
        if lim is None:
            lim = "none"
        if isinstance(lim, os.PathLike):
            lim = str(Path(lim))
        if isinstance(lim, str):
            if lim.lower() in ("auto", "none"):
                lim = lim.lower()
            elif Path(lim).suffix.lower() != ".toml":
                raise InputError(f"limits must be 'auto', 'none' or a .toml file, got {lim!r}")
        else:
            from mjcf.limits import JointLimits

            if not isinstance(lim, JointLimits):
                raise InputError(
                    f"limits must be 'auto', 'none', a .toml path or JointLimits, "
                    f"got {type(lim).__name__}"
                )
        object.__setattr__(self, "limits", lim)
        object.__setattr__(self, "density", _positive("density", self.density))
        if self.total_mass is not None:
            object.__setattr__(self, "total_mass", _positive("total_mass", self.total_mass))
        if self.contact_bodies is not None:
            cb = self.contact_bodies
            if isinstance(cb, str):
                cb = [s for s in cb.split(",") if s.strip()]
            names = tuple(str(s).strip() for s in cb)
            if any(not n for n in names):
                raise InputError("contact_bodies must be non-empty names")
            object.__setattr__(self, "contact_bodies", names)
        if not isinstance(self.hull_max_faces, int) or self.hull_max_faces < 8:
            raise InputError(f"hull_max_faces must be an integer >= 8, got {self.hull_max_faces}")
        object.__setattr__(
            self,
            "translation_tol",
            _positive("translation_tol", self.translation_tol, allow_zero=True),
        )
        p = _positive("radius_percentile", self.radius_percentile)
        if p > 100:
            raise InputError(f"radius_percentile must be in (0, 100], got {p}")
        object.__setattr__(self, "radius_percentile", p)
        object.__setattr__(
            self,
            "skin_floor_tolerance",
            _positive("skin_floor_tolerance", self.skin_floor_tolerance, allow_zero=True),
        )
        object.__setattr__(self, "skin_floor", bool(self.skin_floor))
        object.__setattr__(
            self, "exclude_reference_overlaps", bool(self.exclude_reference_overlaps)
        )
        object.__setattr__(self, "actuators", bool(self.actuators))
        object.__setattr__(self, "floor", bool(self.floor))

    def to_dict(self) -> dict[str, object]:
        """JSON-ready description (limits objects are summarised by their source)."""
        lim = self.limits
        return {
            "joint_type": self.joint_type,
            "geometry": self.geometry,
            "limits": lim if isinstance(lim, str) else f"JointLimits({lim.source})",  # type: ignore[union-attr]
            "density": self.density,
            "total_mass": self.total_mass,
            "contact_bodies": None if self.contact_bodies is None else list(self.contact_bodies),
            "actuators": self.actuators,
            "hull_max_faces": self.hull_max_faces,
            "translations": self.translations,
            "translation_tol": self.translation_tol,
            "floor": self.floor,
            "radius_percentile": self.radius_percentile,
            "skin_floor": self.skin_floor,
            "skin_floor_tolerance": self.skin_floor_tolerance,
            "exclude_reference_overlaps": self.exclude_reference_overlaps,
        }
