"""Joint limits: inferred from reference motions, read from TOML overrides, merged.

A joint's limit is expressed in the coordinates the MuJoCo model uses for it
(conventions shared with :mod:`mjcf.build` and its ``JointMap``):

- **ball** joints: ``qpos = conj(rest[j]) ⊗ R_local[j]`` (wxyz), so ``qpos0`` is the
  rest pose. MuJoCo's ball ``range = [0, max_angle]`` bounds the total rotation angle
  of that quaternion: a cone-style limit around the rest pose. :class:`JointLimits`
  stores ``max_angle`` (rad) per joint.
- **hinge3** joints: three hinges about the body's local axes in the joint's Euler
  order (``skeleton.rotation_orders[j]``, default ``"ZXY"``), with angles
  ``quat_to_euler(conj(rest[j]) ⊗ R_local[j], order)`` (intrinsic), named
  ``<joint>_<axis>``. A hinge is continuous in MuJoCo, so a trajectory's angles are
  unwrapped over time (a motion that crosses ±π continues past it instead of jumping
  by 2π); limits are per axis ``[lo, hi]`` (rad) in that unwrapped space, rows in the
  joint's Euler order.

A joint that appears in neither mapping is free (unlimited). The root joint carries
the free joint and is never limited.

Inference (:func:`infer_limits`) takes the observed range over every frame of every
reference motion (e.g. all clips of an asset), widens it by ``margin_deg`` and enforces
a minimum range ``min_range_deg`` so joints that never move in the references (ears,
twist bones, unused tail segments) keep some freedom for refinement and simulation:

- ball: ``max_angle = min(π, max(observed_max + margin, min_range))``;
- hinge axis: ``[observed_lo − margin, observed_hi + margin]``, then widened
  symmetrically about the observed centre to at least ``±min_range``; an axis whose
  observed range exceeds ``2π − margin`` (it turns all the way round) is left free,
  stored as ``[-inf, inf]``.

Overrides file (TOML, degrees)::

    [defaults]
    margin_deg = 10          # margin used when inferring the other joints
    min_range_deg = 20       # minimum range used when inferring
    auto = true              # false: joints not listed here stay free
    free = ["Tail*", "Ear?"] # exact names or fnmatch globs left unlimited

    [joints.LeftKnee]        # ball model: cone half-angle
    max_deg = 150

    [joints.LeftElbow]       # hinge3 model: per axis; omitted axes keep their
    x = [-10, 150]           #   inferred range; "free" leaves one axis unlimited
    z = "free"

    [joints.Neck]
    free = true

Names that are not bare TOML keys are quoted: ``[joints."mixamorig:Hips"]``.
"""

from __future__ import annotations

import fnmatch
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from act_phys._atomic import atomic_path
from act_phys.errors import FormatError, InputError, MotionError
from act_phys.motion import Motion
from act_phys.rotations import EULER_ORDERS, quat_angle, quat_conj, quat_mul, quat_to_euler
from act_phys.skeleton import Skeleton

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser, packaged as tomli
    import tomli as tomllib  # type: ignore[no-redef]

__all__ = [
    "DEFAULT_MARGIN_DEG",
    "DEFAULT_MIN_RANGE_DEG",
    "DEFAULT_ORDER",
    "JOINT_TYPES",
    "JointLimits",
    "ball_angles",
    "hinge_angles",
    "infer_limits",
    "limits_for_model",
    "merge",
    "read_limits_toml",
    "resolve_limits",
    "to_toml",
]

#: Euler order of a hinge triple when the skeleton does not carry one.
DEFAULT_ORDER = "ZXY"
#: Margin added to the observed range when inferring limits, degrees.
DEFAULT_MARGIN_DEG = 10.0
#: Minimum cone angle (ball) or half-width about the observed centre (hinge axis) of an
#: inferred limit, degrees.
DEFAULT_MIN_RANGE_DEG = 20.0
JOINT_TYPES = ("ball", "hinge3")

_FREE_AXIS = (-math.inf, math.inf)


def _order_of(skeleton: Skeleton, j: int) -> str:
    orders = skeleton.rotation_orders
    return DEFAULT_ORDER if orders is None else orders[j]


# ---------------------------------------------------------------------- the type


def _hinge_array(value: ArrayLike, joint: str) -> NDArray[np.float64]:
    a = np.array(value, dtype=np.float64)
    if a.shape != (3, 2):
        raise InputError(f"joint {joint!r}: hinge limits must have shape (3, 2), got {a.shape}")
    for k in range(3):
        lo, hi = a[k]
        unset = np.isnan(lo) and np.isnan(hi)
        free = lo == -math.inf and hi == math.inf
        if unset or free:
            continue
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise InputError(
                f"joint {joint!r}, axis {k}: limits must be finite, [-inf, inf] (free) "
                f"or [nan, nan] (unset), got [{lo}, {hi}]"
            )
        if lo > hi:
            raise InputError(f"joint {joint!r}, axis {k}: lower limit {lo} > upper limit {hi}")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class JointLimits:
    """Per-joint limits of a MuJoCo body built from a skeleton.

    Parameters
    ----------
    ball : mapping str → float
        Joint name → maximum rotation angle from the rest pose, rad, in ``[0, π]``.
    hinge : mapping str → (3, 2) float
        Joint name → per-axis ``[lo, hi]`` in rad, rows in the joint's Euler order
        (``orders``). A row ``[-inf, inf]`` is a free axis; ``[nan, nan]`` is an axis
        left unset (it inherits the base range in :func:`merge`, and is free otherwise).
    source : str
        Where the limits came from (``"inferred from 3 motions"``, a file path, ...).
    margin_deg : float
        Margin used (inference) or requested (overrides file) in degrees.
    orders : mapping str → str
        Euler order of each hinge joint (default :data:`DEFAULT_ORDER`).
    free : frozenset of str
        Joints explicitly left free (by an overrides file); disjoint from the others.
    min_range_deg : float
        Minimum range used (inference) or requested (overrides file), degrees.
    auto : bool
        For an overrides file: whether joints it does not list get inferred limits.
    """

    ball: Mapping[str, float] = field(default_factory=dict)
    hinge: Mapping[str, NDArray[np.float64]] = field(default_factory=dict)
    source: str = ""
    margin_deg: float = DEFAULT_MARGIN_DEG
    orders: Mapping[str, str] = field(default_factory=dict)
    free: frozenset[str] = frozenset()
    min_range_deg: float = DEFAULT_MIN_RANGE_DEG
    auto: bool = True

    def __post_init__(self) -> None:
        ball: dict[str, float] = {}
        for name, angle in dict(self.ball).items():
            a = float(angle)
            if not (0.0 <= a <= math.pi + 1e-12):
                raise InputError(
                    f"joint {name!r}: ball limit must be an angle in [0, π] rad, got {a}"
                )
            ball[str(name)] = min(a, math.pi)
        hinge = {str(n): _hinge_array(v, str(n)) for n, v in dict(self.hinge).items()}
        both = sorted(set(ball) & set(hinge))
        if both:
            raise InputError(f"joints {both} have both ball and hinge limits")
        free = frozenset(str(n) for n in self.free)
        clash = sorted(free & (set(ball) | set(hinge)))
        if clash:
            raise InputError(f"joints {clash} are declared free and also limited")
        orders = {str(n): str(o).upper() for n, o in dict(self.orders).items()}
        for n, o in orders.items():
            if o not in EULER_ORDERS:
                raise InputError(
                    f"joint {n!r}: unknown Euler order {o!r}; use one of {EULER_ORDERS}"
                )
        for n in hinge:
            orders.setdefault(n, DEFAULT_ORDER)
        for name, value in (("margin_deg", self.margin_deg), ("min_range_deg", self.min_range_deg)):
            v = float(value)
            if not (np.isfinite(v) and 0.0 <= v <= 180.0):
                raise InputError(f"{name} must be in [0, 180] degrees, got {value}")
        object.__setattr__(self, "ball", MappingProxyType(ball))
        object.__setattr__(self, "hinge", MappingProxyType(hinge))
        object.__setattr__(self, "orders", MappingProxyType(orders))
        object.__setattr__(self, "free", free)
        object.__setattr__(self, "margin_deg", float(self.margin_deg))
        object.__setattr__(self, "min_range_deg", float(self.min_range_deg))
        object.__setattr__(self, "source", str(self.source))
        object.__setattr__(self, "auto", bool(self.auto))

    @property
    def joints(self) -> tuple[str, ...]:
        """Names of the limited joints (ball first, then hinge, each in insertion order)."""
        return (*self.ball, *self.hinge)

    def __len__(self) -> int:
        return len(self.ball) + len(self.hinge)

    def axis_names(self, joint: str) -> tuple[str, str, str]:
        """MuJoCo hinge names of ``joint``'s three axes, in row order."""
        order = self.orders.get(joint, DEFAULT_ORDER)
        return tuple(f"{joint}_{a.lower()}" for a in order)  # type: ignore[return-value]

    def check_skeleton(self, skeleton: Skeleton) -> None:
        """Raise :class:`InputError` if a limited or free joint is not in ``skeleton``
        (or is its root, which carries the free joint)."""
        valid = set(skeleton.names[1:])
        unknown = [n for n in (*self.joints, *sorted(self.free)) if n not in valid]
        if unknown:
            raise InputError(
                f"limits name joints that are not limitable joints of the skeleton: "
                f"{unknown}; valid joints are {list(skeleton.names[1:])} (the root "
                f"{skeleton.names[0]!r} has a free joint)"
            )

    def __repr__(self) -> str:
        return (
            f"JointLimits({len(self.ball)} ball, {len(self.hinge)} hinge, "
            f"{len(self.free)} free, margin={self.margin_deg:g}°, source={self.source!r})"
        )


# ---------------------------------------------------------------------- angles


def _check_motions(skeleton: Skeleton, motions: Sequence[Motion] | Motion) -> list[Motion]:
    if isinstance(motions, Motion):
        motions = [motions]
    out = list(motions)
    if not out:
        raise InputError("inferring joint limits needs at least one reference motion")
    for i, m in enumerate(out):
        if not isinstance(m, Motion):
            raise InputError(f"motion {i} is a {type(m).__name__}, not a Motion")
        if m.skeleton.names != skeleton.names:
            raise MotionError(
                f"motion {i} ({m.name!r}) is on a different skeleton: its joints "
                f"{list(m.skeleton.names)[:5]}... do not match {list(skeleton.names)[:5]}..."
            )
        if m.num_frames == 0:
            raise MotionError(f"motion {i} ({m.name!r}) has no frames")
    return out


def _relative(skeleton: Skeleton, motion: Motion) -> NDArray[np.float64]:
    """(T, J, 4) rotations relative to the rest pose: ``conj(rest) ⊗ R_local``."""
    return quat_mul(quat_conj(skeleton.rest_local_rotations)[None], motion.rotations)


def ball_angles(skeleton: Skeleton, motion: Motion) -> NDArray[np.float64]:
    """(T, J) rotation angle of each joint away from its rest rotation, rad in [0, π]:
    the quantity a ball joint's ``range`` limits."""
    return quat_angle(_relative(skeleton, motion))


def hinge_angles(skeleton: Skeleton, motion: Motion, *, unwrap: bool = True) -> NDArray[np.float64]:
    """(T, J, 3) hinge-triple angles, rad, per joint in its Euler order.

    ``quat_to_euler(conj(rest) ⊗ R_local, order)``; with ``unwrap`` each angle is
    unwrapped along time (continuous past ±π, starting from the first frame's principal
    value), which is how a continuous MuJoCo hinge represents the motion.
    """
    rel = _relative(skeleton, motion)
    T, J = rel.shape[:2]
    out = np.empty((T, J, 3))
    orders = [_order_of(skeleton, j) for j in range(J)]
    for order in sorted(set(orders)):
        idx = [j for j in range(J) if orders[j] == order]
        out[:, idx] = quat_to_euler(rel[:, idx], order)
    if unwrap and T > 1:
        out = np.unwrap(out, axis=0)
    return out


# ---------------------------------------------------------------------- inference


def infer_limits(
    skeleton: Skeleton,
    motions: Sequence[Motion] | Motion,
    *,
    joint_type: str = "ball",
    margin_deg: float = DEFAULT_MARGIN_DEG,
    min_range_deg: float = DEFAULT_MIN_RANGE_DEG,
) -> JointLimits:
    """Limits that contain every frame of ``motions``, widened by a margin.

    Parameters
    ----------
    skeleton : Skeleton
    motions : Motion or sequence of Motion
        Reference motions on ``skeleton`` (e.g. every clip of an asset).
    joint_type : "ball" or "hinge3"
    margin_deg : float
        Added to the observed range on every side, degrees.
    min_range_deg : float
        Minimum cone angle (ball) or half-width about the observed centre (hinge axis),
        degrees; applies to joints that barely move in the references.

    Returns
    -------
    JointLimits
        One entry per non-root joint (ball or hinge); see the module docstring for
        the rules, including free hinge axes that turn all the way round.
    """
    if joint_type not in JOINT_TYPES:
        raise InputError(f"joint_type must be one of {JOINT_TYPES}, got {joint_type!r}")
    for name, value in (("margin_deg", margin_deg), ("min_range_deg", min_range_deg)):
        if not (np.isfinite(value) and 0.0 <= value <= 180.0):
            raise InputError(f"{name} must be in [0, 180] degrees, got {value}")
    ms = _check_motions(skeleton, motions)
    margin = math.radians(margin_deg)
    min_range = math.radians(min_range_deg)
    names = skeleton.names
    J = skeleton.num_joints
    source = f"inferred from {len(ms)} motion{'s' if len(ms) != 1 else ''}"
    if joint_type == "ball":
        peak = np.zeros(J)
        for m in ms:
            peak = np.maximum(peak, ball_angles(skeleton, m).max(axis=0))
        ball = {
            names[j]: min(math.pi, max(float(peak[j]) + margin, min_range)) for j in range(1, J)
        }
        return JointLimits(
            ball=ball, source=source, margin_deg=margin_deg, min_range_deg=min_range_deg
        )
    lo = np.full((J, 3), np.inf)
    hi = np.full((J, 3), -np.inf)
    for m in ms:
        a = hinge_angles(skeleton, m)
        lo = np.minimum(lo, a.min(axis=0))
        hi = np.maximum(hi, a.max(axis=0))
    hinge: dict[str, NDArray[np.float64]] = {}
    orders: dict[str, str] = {}
    for j in range(1, J):
        rows = np.empty((3, 2))
        for k in range(3):
            if hi[j, k] - lo[j, k] > 2.0 * math.pi - margin:
                # The axis turns (almost) all the way round: any finite range would
                # either cut the reference or be meaningless.
                rows[k] = _FREE_AXIS
                continue
            a, b = lo[j, k] - margin, hi[j, k] + margin
            centre = 0.5 * (lo[j, k] + hi[j, k])
            rows[k] = (min(a, centre - min_range), max(b, centre + min_range))
        hinge[names[j]] = rows
        orders[names[j]] = _order_of(skeleton, j)
    return JointLimits(
        hinge=hinge,
        source=source,
        margin_deg=margin_deg,
        orders=orders,
        min_range_deg=min_range_deg,
    )


# ---------------------------------------------------------------------- merging


def merge(
    auto: JointLimits, overrides: JointLimits, *, joint_type: str | None = None
) -> JointLimits:
    """``auto`` with ``overrides`` applied joint by joint.

    An overridden joint takes the override's limit; a hinge override with unset axes
    (``nan`` rows) keeps ``auto``'s range on those axes (free if ``auto`` has none);
    joints in ``overrides.free`` become free. When ``overrides.auto`` is false, joints
    the overrides do not mention are free instead of keeping ``auto``'s limits.

    A ball override (cone ``max``) on a hinge3 model becomes ``[-max, max]`` on every
    axis (a box that contains the cone for small angles; documented approximation). A
    per-axis override on a ball model raises :class:`InputError`: a cone cannot
    express it.

    ``joint_type`` is the model's joint type; by default ``"hinge3"`` when ``auto`` has
    hinge entries and ``"ball"`` otherwise.
    """
    if joint_type is None:
        joint_type = "hinge3" if auto.hinge else "ball"
    if joint_type not in JOINT_TYPES:
        raise InputError(f"joint_type must be one of {JOINT_TYPES}, got {joint_type!r}")
    keep_auto = overrides.auto
    ball = dict(auto.ball) if keep_auto else {}
    hinge = {n: np.array(v) for n, v in auto.hinge.items()} if keep_auto else {}
    orders = dict(auto.orders)
    for name in overrides.free:
        ball.pop(name, None)
        hinge.pop(name, None)
    for name, angle in overrides.ball.items():
        if joint_type == "ball":
            ball[name] = angle
        else:
            hinge[name] = np.array([[-angle, angle]] * 3)
    for name, rows in overrides.hinge.items():
        if joint_type == "ball":
            raise InputError(
                f"joint {name!r}: per-axis limits need a hinge3 model (--joint-type hinge3); "
                "for a ball joint give max_deg"
            )
        base = auto.hinge.get(name)
        if base is not None and overrides.orders.get(name, DEFAULT_ORDER) != auto.orders.get(
            name, DEFAULT_ORDER
        ):
            base = None
        new = np.array(rows)
        for k in range(3):
            if np.isnan(new[k]).all():
                new[k] = base[k] if base is not None else _FREE_AXIS
        hinge[name] = new
        orders.setdefault(name, overrides.orders.get(name, DEFAULT_ORDER))
    for rows in hinge.values():
        # Unset rows left over from a hinge override without auto (keep_auto false)
        # are free axes.
        rows[np.isnan(rows).all(axis=1)] = _FREE_AXIS
    src = f"{auto.source} + overrides {overrides.source}" if auto.source else overrides.source
    return JointLimits(
        ball=ball,
        hinge=hinge,
        source=src,
        margin_deg=auto.margin_deg,
        orders={n: orders.get(n, DEFAULT_ORDER) for n in hinge},
        free=overrides.free,
        min_range_deg=auto.min_range_deg,
    )


# ---------------------------------------------------------------------- TOML


_LINE_RE = re.compile(r"at line (\d+)")
_AXES = ("x", "y", "z")


def _number(value: Any, path: Path, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise FormatError(f"{key}: expected a number, got {value!r}", path=path)
    v = float(value)
    if not np.isfinite(v):
        raise FormatError(f"{key}: expected a finite number, got {value!r}", path=path)
    return v


def _degrees(value: Any, path: Path, key: str, lo: float, hi: float) -> float:
    v = _number(value, path, key)
    if not lo <= v <= hi:
        raise FormatError(f"{key}: expected degrees in [{lo:g}, {hi:g}], got {v:g}", path=path)
    return v


def _unknown_joint(name: str, skeleton: Skeleton, path: Path, key: str) -> FormatError:
    if name == skeleton.names[0]:
        return FormatError(
            f"{key}: {name!r} is the root joint, which has a free joint and cannot be limited",
            path=path,
        )
    return FormatError(
        f"{key}: no joint named {name!r} in the skeleton; valid joints are "
        f"{list(skeleton.names[1:])}",
        path=path,
    )


def read_limits_toml(path: str | os.PathLike[str], skeleton: Skeleton) -> JointLimits:
    """Per-joint overrides from a TOML file (format in the module docstring).

    Returns a :class:`JointLimits` to :func:`merge` onto inferred limits: its ``free``
    holds the joints the file leaves free, ``auto``/``margin_deg``/``min_range_deg``
    the file's ``[defaults]``. Raises :class:`FormatError` naming the file and the
    offending key (unknown joints list the valid names).
    """
    p = Path(path)
    if not p.is_file():
        raise FormatError("no such limits file", path=p)
    try:
        with p.open("rb") as f:
            doc = tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        m = _LINE_RE.search(str(exc))
        raise FormatError(
            f"not valid TOML: {exc}", path=p, line=int(m.group(1)) if m else None
        ) from None
    except UnicodeDecodeError as exc:
        raise FormatError(f"not UTF-8 text: {exc}", path=p) from None
    unknown_top = sorted(set(doc) - {"defaults", "joints"})
    if unknown_top:
        raise FormatError(
            f"{unknown_top[0]}: unknown table; a limits file has [defaults] and [joints.NAME]",
            path=p,
        )
    defaults = doc.get("defaults", {})
    if not isinstance(defaults, dict):
        raise FormatError("defaults: expected a table", path=p)
    allowed_defaults = {"margin_deg", "min_range_deg", "auto", "free"}
    for k in defaults:
        if k not in allowed_defaults:
            raise FormatError(
                f"defaults.{k}: unknown key; allowed: {sorted(allowed_defaults)}", path=p
            )
    margin = _degrees(
        defaults.get("margin_deg", DEFAULT_MARGIN_DEG), p, "defaults.margin_deg", 0, 180
    )
    min_range = _degrees(
        defaults.get("min_range_deg", DEFAULT_MIN_RANGE_DEG), p, "defaults.min_range_deg", 0, 180
    )
    auto = defaults.get("auto", True)
    if not isinstance(auto, bool):
        raise FormatError(f"defaults.auto: expected true or false, got {auto!r}", path=p)
    patterns = defaults.get("free", [])
    if isinstance(patterns, str):
        patterns = [patterns]
    if not isinstance(patterns, list) or not all(isinstance(s, str) for s in patterns):
        raise FormatError("defaults.free: expected a list of joint names or globs", path=p)
    limitable = skeleton.names[1:]
    free: set[str] = set()
    for i, pat in enumerate(patterns):
        hits = [pat] if pat in limitable else fnmatch.filter(limitable, pat)
        if not hits:
            raise FormatError(
                f"defaults.free[{i}]: {pat!r} matches no joint; valid joints are {list(limitable)}",
                path=p,
            )
        free.update(hits)

    joints = doc.get("joints", {})
    if not isinstance(joints, dict):
        raise FormatError("joints: expected tables [joints.NAME]", path=p)
    ball: dict[str, float] = {}
    hinge: dict[str, NDArray[np.float64]] = {}
    orders: dict[str, str] = {}
    index = {n: i for i, n in enumerate(skeleton.names)}
    for name, entry in joints.items():
        key = f"joints.{name}"
        if name not in index or index[name] == 0:
            raise _unknown_joint(name, skeleton, p, key)
        if not isinstance(entry, dict):
            raise FormatError(f"{key}: expected a table (max_deg, x/y/z or free)", path=p)
        allowed = {"max_deg", "free", *_AXES}
        for k in entry:
            if k not in allowed:
                raise FormatError(f"{key}.{k}: unknown key; allowed: {sorted(allowed)}", path=p)
        if "free" in entry:
            if not isinstance(entry["free"], bool):
                raise FormatError(f"{key}.free: expected true or false", path=p)
            if entry["free"]:
                if len(entry) > 1:
                    raise FormatError(f"{key}: free = true cannot be combined with limits", path=p)
                free.add(name)
                continue
        axes = [a for a in _AXES if a in entry]
        if "max_deg" in entry and axes:
            raise FormatError(
                f"{key}: give either max_deg (ball) or x/y/z (hinge3), not both", path=p
            )
        if name in free:
            raise FormatError(
                f"{key}: joint is declared free in defaults.free and limited here", path=p
            )
        if "max_deg" in entry:
            ball[name] = math.radians(_degrees(entry["max_deg"], p, f"{key}.max_deg", 0, 180))
            continue
        if not axes:
            continue
        order = _order_of(skeleton, index[name])
        rows = np.full((3, 2), np.nan)
        for a in axes:
            akey = f"{key}.{a}"
            v = entry[a]
            row = order.index(a.upper())
            if v == "free":
                rows[row] = _FREE_AXIS
                continue
            if not isinstance(v, list) or len(v) != 2:
                raise FormatError(
                    f'{akey}: expected [lo, hi] in degrees or "free", got {v!r}', path=p
                )
            lo, hi = (_number(x, p, akey) for x in v)
            if lo > hi:
                raise FormatError(f"{akey}: lower limit {lo:g} is above upper limit {hi:g}", path=p)
            rows[row] = (math.radians(lo), math.radians(hi))
        hinge[name] = rows
        orders[name] = order
    return JointLimits(
        ball=ball,
        hinge=hinge,
        source=str(p),
        margin_deg=margin,
        orders=orders,
        free=frozenset(free),
        min_range_deg=min_range,
        auto=auto,
    )


_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_string(s: str) -> str:
    out = ['"']
    for ch in s:
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _toml_key(s: str) -> str:
    return s if _BARE_KEY.match(s) else _toml_string(s)


def _deg(x: float) -> str:
    # repr keeps every bit, so write → read is exact up to the degree conversion.
    return repr(math.degrees(x))


def to_toml(limits: JointLimits, path: str | os.PathLike[str]) -> Path:
    """Write ``limits`` as a limits TOML file (degrees) that :func:`read_limits_toml`
    reads back; a starting point for hand-edited overrides. Returns the path."""
    lines = [
        "# act-phys joint limits (degrees).",
        f"# source: {limits.source}".rstrip(),
        "# Ball joints: max_deg = cone half-angle from the rest pose.",
        '# Hinge3 joints: x/y/z = [lo, hi] per axis (unwrapped), or "free".',
        "",
        "[defaults]",
        f"margin_deg = {limits.margin_deg!r}",
        f"min_range_deg = {limits.min_range_deg!r}",
        f"auto = {'true' if limits.auto else 'false'}",
    ]
    if limits.free:
        lines.append("free = [" + ", ".join(_toml_string(n) for n in sorted(limits.free)) + "]")
    for name, angle in limits.ball.items():
        lines += ["", f"[joints.{_toml_key(name)}]", f"max_deg = {_deg(angle)}"]
    for name, rows in limits.hinge.items():
        order = limits.orders.get(name, DEFAULT_ORDER)
        lines += ["", f"[joints.{_toml_key(name)}]"]
        for a in _AXES:
            lo, hi = rows[order.index(a.upper())]
            if np.isnan(lo):
                continue
            if lo == -math.inf and hi == math.inf:
                lines.append(f'{a} = "free"')
            else:
                lines.append(f"{a} = [{_deg(lo)}, {_deg(hi)}]")
    text = "\n".join(lines) + "\n"
    target = Path(path)
    with atomic_path(target) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return target


# ---------------------------------------------------------------------- entry points


def resolve_limits(
    skeleton: Skeleton,
    motions: Sequence[Motion] | Motion,
    spec: str | os.PathLike[str] | JointLimits | None,
    *,
    joint_type: str = "ball",
) -> JointLimits | None:
    """The limits a builder should apply for a ``--limits`` value.

    ``"none"``/``None`` → ``None`` (all joints free); ``"auto"`` → inferred from
    ``motions`` (``None`` when there are none); a ``.toml`` path → that file's
    overrides merged onto inferred limits (inferred with the file's
    ``margin_deg``/``min_range_deg``; with ``auto = false`` or no motions, only the
    listed joints are limited); a :class:`JointLimits` is
    returned after checking its joint names against ``skeleton``.
    """
    if spec is None or (isinstance(spec, str) and spec.lower() == "none"):
        return None
    if isinstance(spec, JointLimits):
        spec.check_skeleton(skeleton)
        return spec
    if joint_type not in JOINT_TYPES:
        raise InputError(f"joint_type must be one of {JOINT_TYPES}, got {joint_type!r}")
    ms = [motions] if isinstance(motions, Motion) else list(motions)
    if isinstance(spec, str) and spec.lower() == "auto":
        # Without reference motions there is nothing to infer from: joints stay free.
        return infer_limits(skeleton, ms, joint_type=joint_type) if ms else None
    path = Path(spec)
    if path.suffix.lower() != ".toml":
        raise InputError(f"limits must be 'auto', 'none' or a .toml file, got {str(spec)!r}")
    overrides = read_limits_toml(path, skeleton)
    if overrides.auto and ms:
        auto = infer_limits(
            skeleton,
            ms,
            joint_type=joint_type,
            margin_deg=overrides.margin_deg,
            min_range_deg=overrides.min_range_deg,
        )
    else:
        auto = JointLimits(source="", margin_deg=overrides.margin_deg, auto=False)
    return merge(auto, overrides, joint_type=joint_type)


def limits_for_model(model: Any) -> JointLimits:
    """The limits a compiled ``mujoco.MjModel`` carries (``jnt_limited``/``jnt_range``).

    Ball joints map to their body's name (the skeleton joint); hinges named
    ``<joint>_<axis>`` are grouped per body into a (3, 2) array in the body's hinge
    order, unlimited axes as ``[-inf, inf]``. Joints with no limit at all are left
    out; free and slide joints are ignored.
    """
    import mujoco

    ball: dict[str, float] = {}
    hinge_rows: dict[str, list[tuple[str, float, float]]] = {}
    for i in range(model.njnt):
        jtype = int(model.jnt_type[i])
        body = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(model.jnt_bodyid[i])) or ""
        limited = bool(model.jnt_limited[i])
        lo, hi = (float(x) for x in model.jnt_range[i])
        if jtype == mujoco.mjtJoint.mjJNT_BALL:
            if limited:
                ball[body] = min(hi, math.pi)
        elif jtype == mujoco.mjtJoint.mjJNT_HINGE:
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, i) or ""
            axis = name.rsplit("_", 1)[-1].upper() if "_" in name else ""
            if axis not in ("X", "Y", "Z"):
                vec = np.abs(model.jnt_axis[i])
                axis = "XYZ"[int(np.argmax(vec))]
            hinge_rows.setdefault(body, []).append(
                (axis, lo, hi) if limited else (axis, -math.inf, math.inf)
            )
    hinge: dict[str, NDArray[np.float64]] = {}
    orders: dict[str, str] = {}
    for body, rows in hinge_rows.items():
        order = "".join(a for a, _, _ in rows)
        if len(rows) != 3 or order not in EULER_ORDERS:
            continue
        arr = np.array([[lo, hi] for _, lo, hi in rows])
        if np.all(np.isinf(arr)):
            continue
        hinge[body] = arr
        orders[body] = order
    return JointLimits(ball=ball, hinge=hinge, source="model", orders=orders)
