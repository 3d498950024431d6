"""The retargeting map: which source point drives which robot point, read from TOML.

A :class:`Mapping` says, for one source skeleton and one robot model:

- which source joint or end site drives which robot body or site (:class:`PointMap`),
  with a position weight, an orientation weight, an optional offset in the robot
  body's (or site's) frame and the limb whose length factor scales it;
- which robot bodies are feet, and which source points decide when each is in contact
  with the ground (:class:`Foot`);
- the source's up axis, facing and floor, and the robot's (:class:`Frame`);
- the scale: a uniform factor and per-limb factors, ``"auto"`` to fit them
  (:mod:`retarget.scale`).

File format (``format = "act-phys retarget map 1"``)
---------------------------------------------------
::

    format = "act-phys retarget map 1"

    [source]
    up = "+Z"            # the loaded motion's up axis (act-phys importers give Z-up)
    forward = "auto"     # facing in the rest pose: "+X", "-Y", ... or "auto"
    floor = "auto"       # floor height in the source, m, or "auto" (from the feet)
    root = "Hips"        # optional: the source joint the robot root follows

    [robot]
    up = "+Z"
    forward = "+X"
    root = "pelvis"      # optional: the robot's floating-base body

    [scale]
    uniform = "auto"     # robot metres per source metre, or "auto" (leg length first)
    limbs = "auto"       # "auto", "none" (uniform only) or {left_leg = 1.02, ...}

    [[foot]]
    robot = "left_ankle_roll_link"           # a robot body that touches the ground
    source = ["LeftFoot", "LeftToeBase"]     # source points that decide its contacts

    [[point]]
    source = "LeftLeg"                       # a source joint or end site
    body = "left_knee_link"                  # a robot body ... (or: site = "...")
    position_weight = 1.0
    orientation_weight = 0.0
    offset = [0.0, 0.0, 0.0]                 # m, in the robot body's (site's) frame
    limb = "left_leg"
    segment = "scaled"   # or "robot": keep the robot's own offset from the parent point

Axis strings are ``"+X"``, ``"-X"``, ``"+Y"``, ``"-Y"``, ``"+Z"`` or ``"-Z"`` (the sign
may be omitted). Unknown keys are errors (a misspelt weight must not be silently
ignored). :func:`load_mapping` raises :class:`~act_phys.errors.FormatError` naming the
file, the key and, where it can be found, the line; :meth:`Mapping.validate` raises
:class:`~act_phys.errors.MappingError` listing the robot's bodies (or sites) or the
source's joints and end sites when a name does not exist.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Iterable, Sequence
from collections.abc import Mapping as AbcMapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from act_phys._atomic import atomic_path
from act_phys.errors import FormatError, MappingError

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - the tomli dependency covers 3.10
    import tomli as tomllib  # type: ignore[no-redef]

__all__ = [
    "AXES",
    "MAP_FORMAT",
    "Foot",
    "Frame",
    "Mapping",
    "PointMap",
    "ScaleSpec",
    "axis_vector",
    "load_mapping",
    "mapping_from_points",
    "save_mapping",
]

MAP_FORMAT = "act-phys retarget map 1"
AXES = ("+X", "-X", "+Y", "-Y", "+Z", "-Z")
_AXIS_VEC = {
    "+X": (1.0, 0.0, 0.0),
    "-X": (-1.0, 0.0, 0.0),
    "+Y": (0.0, 1.0, 0.0),
    "-Y": (0.0, -1.0, 0.0),
    "+Z": (0.0, 0.0, 1.0),
    "-Z": (0.0, 0.0, -1.0),
}


def _axis(value: object, what: str, *, allow_auto: bool = False) -> str:
    """Normalise an axis string (``"y"`` → ``"+Y"``); ``"auto"`` where allowed."""
    if isinstance(value, str):
        v = value.strip().upper()
        if allow_auto and v == "AUTO":
            return "auto"
        if v in ("X", "Y", "Z"):
            v = "+" + v
        if v in _AXIS_VEC:
            return v
    allowed = list(AXES) + (["auto"] if allow_auto else [])
    raise MappingError(f"{what} must be one of {allowed}, got {value!r}")


def axis_vector(axis: str) -> NDArray[np.float64]:
    """The unit vector (3,) of an axis string such as ``"-Y"``."""
    return np.array(_AXIS_VEC[_axis(axis, "axis")])


def _weight(value: object, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MappingError(f"{what} must be a number >= 0, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v < 0:
        raise MappingError(f"{what} must be a finite number >= 0, got {value!r}")
    return v


def _name(value: object, what: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise MappingError(f"{what} must be a non-empty string, got {value!r}")
    return value


# --------------------------------------------------------------------------- parts


@dataclass(frozen=True)
class PointMap:
    """One keypoint: source joint or end site ``source`` drives robot ``robot``.

    Parameters
    ----------
    source : str
        A source joint or end-site name.
    robot : str
        A robot body name (``kind == "body"``) or site name (``kind == "site"``).
    kind : {"body", "site"}
    position_weight : float
        Weight of the squared position error (per m²), >= 0.
    orientation_weight : float
        Weight of the orientation error (per rad², against the source joint's frame
        calibrated at rest), >= 0. 0 disables it.
    offset : (3,) float
        The robot point is ``offset`` (m) from the body origin (or the site), in the
        body's (or site's) frame.
    limb : str
        Name of the limb whose length factor scales the segment from this point's
        mapped parent to it (:mod:`retarget.scale`); ``""`` means uniform scale only.
    segment : {"scaled", "robot"}
        How the target is placed from the mapped parent's target: ``"scaled"`` — the
        source's segment times ``uniform · f_limb`` (limb bones: keeps the source's
        directions); ``"robot"`` — the robot's own offset from the parent point at its
        reference pose, turned by the parent source joint's rotation (attachments on a
        rigid trunk — hips, shoulders — where the robot's geometry cannot follow the
        source's).
    """

    source: str
    robot: str
    kind: str = "body"
    position_weight: float = 1.0
    orientation_weight: float = 0.0
    offset: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    limb: str = ""
    segment: str = "scaled"

    def __post_init__(self) -> None:
        _name(self.source, "point.source")
        _name(self.robot, f"point {self.source!r}: robot")
        if self.kind not in ("body", "site"):
            raise MappingError(f"point {self.source!r}: kind must be 'body' or 'site'")
        object.__setattr__(
            self, "position_weight", _weight(self.position_weight, "position_weight")
        )
        object.__setattr__(
            self, "orientation_weight", _weight(self.orientation_weight, "orientation_weight")
        )
        off = np.asarray(self.offset, dtype=np.float64).reshape(-1)
        if off.shape != (3,) or not np.all(np.isfinite(off)):
            raise MappingError(f"point {self.source!r}: offset must be 3 finite numbers (m)")
        off = off.copy()
        off.setflags(write=False)
        object.__setattr__(self, "offset", off)
        if not isinstance(self.limb, str):
            raise MappingError(f"point {self.source!r}: limb must be a string")
        if self.segment not in ("scaled", "robot"):
            raise MappingError(
                f"point {self.source!r}: segment must be 'scaled' or 'robot', got {self.segment!r}"
            )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PointMap):
            return NotImplemented
        return (
            self.source == other.source
            and self.robot == other.robot
            and self.kind == other.kind
            and self.position_weight == other.position_weight
            and self.orientation_weight == other.orientation_weight
            and np.array_equal(self.offset, other.offset)
            and self.limb == other.limb
            and self.segment == other.segment
        )

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True)
class Foot:
    """A robot body that touches the ground and the source points deciding its contacts.

    Parameters
    ----------
    robot : str
        Robot body name.
    source : tuple of str
        Source joints or end sites of the matching source foot (heel, ball, toe tip):
        the foot is in contact in a frame when the lowest of them is near the source's
        floor and slow (:func:`retarget.to_robot.source_contacts`).
    """

    robot: str
    source: tuple[str, ...]

    def __post_init__(self) -> None:
        _name(self.robot, "foot.robot")
        src = (self.source,) if isinstance(self.source, str) else tuple(self.source)
        if not src:
            raise MappingError(f"foot {self.robot!r}: source must list at least one point")
        for s in src:
            _name(s, f"foot {self.robot!r}: source entry")
        object.__setattr__(self, "source", src)


@dataclass(frozen=True)
class Frame:
    """Up and forward axes (and, for a source, the floor height and the root point).

    ``forward == "auto"`` and ``floor == "auto"`` are resolved from the data
    (:func:`retarget.scale.source_forward`, :func:`retarget.scale.source_floor`).
    """

    up: str = "+Z"
    forward: str = "auto"
    floor: float | str = "auto"
    root: str = ""

    def __post_init__(self) -> None:
        up = _axis(self.up, "up")
        fwd = _axis(self.forward, "forward", allow_auto=True)
        if fwd != "auto" and abs(float(np.dot(axis_vector(up), axis_vector(fwd)))) > 0.5:
            raise MappingError(f"forward {fwd} must be perpendicular to up {up}")
        floor = self.floor
        if isinstance(floor, str):
            if floor.strip().lower() != "auto":
                raise MappingError(f"floor must be a number (m) or 'auto', got {floor!r}")
            floor = "auto"
        else:
            if isinstance(floor, bool) or not isinstance(floor, (int, float)):
                raise MappingError(f"floor must be a number (m) or 'auto', got {floor!r}")
            if not math.isfinite(float(floor)):
                raise MappingError(f"floor must be finite, got {floor!r}")
            floor = float(floor)
        if not isinstance(self.root, str):
            raise MappingError(f"root must be a string, got {self.root!r}")
        object.__setattr__(self, "up", up)
        object.__setattr__(self, "forward", fwd)
        object.__setattr__(self, "floor", floor)


@dataclass(frozen=True)
class ScaleSpec:
    """Scale: ``uniform`` (robot m per source m, or ``"auto"``) and per-limb factors.

    ``limbs`` is ``"auto"`` (fit every limb), ``"none"`` (uniform scale only) or a
    mapping limb name → factor; limbs it does not name are fitted.
    """

    uniform: float | str = "auto"
    limbs: str | tuple[tuple[str, float], ...] = "auto"

    def __post_init__(self) -> None:
        u = self.uniform
        if isinstance(u, str):
            if u.strip().lower() != "auto":
                raise MappingError(f"scale.uniform must be a number > 0 or 'auto', got {u!r}")
            u = "auto"
        else:
            if isinstance(u, bool) or not isinstance(u, (int, float)):
                raise MappingError(f"scale.uniform must be a number > 0 or 'auto', got {u!r}")
            if not math.isfinite(float(u)) or float(u) <= 0:
                raise MappingError(f"scale.uniform must be > 0 and finite, got {u!r}")
            u = float(u)
        limbs = self.limbs
        if isinstance(limbs, str):
            low = limbs.strip().lower()
            if low not in ("auto", "none"):
                raise MappingError(
                    f"scale.limbs must be 'auto', 'none' or a table of factors, got {limbs!r}"
                )
            limbs = low
        else:
            items = limbs.items() if isinstance(limbs, AbcMapping) else limbs
            out = []
            for k, v in items:
                _name(k, "scale.limbs key")
                f = _weight(v, f"scale.limbs.{k}")
                if f <= 0:
                    raise MappingError(f"scale.limbs.{k} must be > 0, got {v!r}")
                out.append((str(k), f))
            limbs = tuple(out)
        object.__setattr__(self, "uniform", u)
        object.__setattr__(self, "limbs", limbs)

    @property
    def limb_overrides(self) -> dict[str, float]:
        """Limb factors fixed by the file (empty for ``"auto"`` / ``"none"``)."""
        return dict(self.limbs) if isinstance(self.limbs, tuple) else {}


# --------------------------------------------------------------------------- mapping


@dataclass(frozen=True)
class Mapping:
    """A complete retargeting map (see the module docstring for the file format).

    Parameters
    ----------
    points : tuple of PointMap
        The keypoints; at least one with a positive position weight.
    feet : tuple of Foot
        The robot's foot bodies with their source contact points (may be empty: no
        contact constraints).
    source, robot : Frame
        Axes (and the source's floor and root).
    scale : ScaleSpec
    notes : tuple of str
        Free comments written at the top of the file (e.g. what ``--auto-map`` decided).
    """

    points: tuple[PointMap, ...]
    feet: tuple[Foot, ...] = ()
    source: Frame = field(default_factory=Frame)
    robot: Frame = field(default_factory=lambda: Frame(forward="+X"))
    scale: ScaleSpec = field(default_factory=ScaleSpec)
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        pts = tuple(self.points)
        if not pts:
            raise MappingError("a mapping needs at least one [[point]]")
        for p in pts:
            if not isinstance(p, PointMap):
                raise MappingError(f"points must be PointMap, got {type(p).__name__}")
        if not any(p.position_weight > 0 for p in pts):
            raise MappingError("at least one point needs position_weight > 0")
        seen: dict[tuple[str, str, str], int] = {}
        for i, p in enumerate(pts):
            key = (p.source, p.kind, p.robot)
            if key in seen:
                raise MappingError(
                    f"points {seen[key]} and {i} both map {p.source!r} to {p.kind} {p.robot!r}"
                )
            seen[key] = i
        feet = tuple(self.feet)
        names = [f.robot for f in feet]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise MappingError(f"feet list robot bodies more than once: {dup}")
        if self.robot.forward == "auto":
            raise MappingError("robot.forward must be an axis (robots state their forward)")
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "feet", feet)
        object.__setattr__(self, "notes", tuple(str(n) for n in self.notes))

    # -- queries
    @property
    def source_names(self) -> tuple[str, ...]:
        """Every source name the map uses (points then feet), without repeats."""
        out: dict[str, None] = {}
        for p in self.points:
            out[p.source] = None
        for f in self.feet:
            for s in f.source:
                out[s] = None
        if self.source.root:
            out[self.source.root] = None
        return tuple(out)

    @property
    def limbs(self) -> tuple[str, ...]:
        """Limb names used by the points, in order of first use."""
        return tuple(dict.fromkeys(p.limb for p in self.points if p.limb))

    def robot_points(self, model: Any) -> Any:
        """The robot end of every point as a :class:`~retarget.kinematics.PointSet`.

        A body point sits at ``offset`` in its body's frame; a site point at the site's
        position plus ``offset`` rotated into the body frame by the site's orientation.
        Raises :class:`MappingError` (listing what exists) for unknown names.
        """
        import mujoco

        from act_phys.rotations import quat_rotate
        from retarget.kinematics import PointSet

        self.validate(model=model)
        bodies, local, names = [], [], []
        for p in self.points:
            if p.kind == "body":
                b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, p.robot)
                bodies.append(b)
                local.append(np.array(p.offset))
            else:
                s = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, p.robot)
                bodies.append(int(model.site_bodyid[s]))
                local.append(model.site_pos[s] + quat_rotate(model.site_quat[s], p.offset))
            names.append(f"{p.source}->{p.robot}")
        local_arr = np.asarray(local).reshape(-1, 3)
        return PointSet(np.asarray(bodies, np.int64), local_arr, tuple(names))

    def replace(self, **changes: Any) -> Mapping:
        return replace(self, **changes)

    # -- validation against the data
    def validate(self, skeleton: Any = None, model: Any = None) -> None:
        """Raise :class:`MappingError` unless every name exists.

        Parameters
        ----------
        skeleton : act_phys.skeleton.Skeleton, optional
            The source; points and feet may name joints or end sites.
        model : mujoco.MjModel, optional
            The robot; ``body`` points and feet name bodies, ``site`` points sites.
        """
        if skeleton is not None:
            known = set(skeleton.names) | set(skeleton.end_site_names)
            bad = [n for n in self.source_names if n not in known]
            if bad:
                raise MappingError(
                    f"the mapping names source joints that do not exist: {bad}. "
                    f"Source joints: {list(skeleton.names)}; "
                    f"end sites: {list(skeleton.end_site_names)}"
                )
        if model is not None:
            import mujoco

            ob, os_ = mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_SITE
            bodies = [mujoco.mj_id2name(model, ob, i) for i in range(model.nbody)]
            sites = [mujoco.mj_id2name(model, os_, i) for i in range(model.nsite)]
            body_set = {b for b in bodies if b}
            site_set = {s for s in sites if s}
            bad_b = [p.robot for p in self.points if p.kind == "body" and p.robot not in body_set]
            bad_b += [f.robot for f in self.feet if f.robot not in body_set]
            if self.robot.root and self.robot.root not in body_set:
                bad_b.append(self.robot.root)
            if bad_b:
                raise MappingError(
                    f"the mapping names robot bodies that do not exist: {bad_b}. "
                    f"Robot bodies: {[b for b in bodies if b]}"
                )
            bad_s = [p.robot for p in self.points if p.kind == "site" and p.robot not in site_set]
            if bad_s:
                raise MappingError(
                    f"the mapping names robot sites that do not exist: {bad_s}. "
                    f"Robot sites: {[s for s in sites if s]}"
                )

    # -- (de)serialisation
    def to_dict(self) -> dict[str, Any]:
        """The TOML document as plain data (what :func:`load_mapping` reads back)."""
        d: dict[str, Any] = {"format": MAP_FORMAT}
        d["source"] = _frame_dict(self.source, source=True)
        d["robot"] = _frame_dict(self.robot, source=False)
        limbs = self.scale.limbs
        d["scale"] = {
            "uniform": self.scale.uniform,
            "limbs": dict(limbs) if isinstance(limbs, tuple) else limbs,
        }
        d["foot"] = [{"robot": f.robot, "source": list(f.source)} for f in self.feet]
        d["point"] = [
            {
                "source": p.source,
                p.kind: p.robot,
                "position_weight": p.position_weight,
                "orientation_weight": p.orientation_weight,
                "offset": [float(x) for x in p.offset],
                "limb": p.limb,
                "segment": p.segment,
            }
            for p in self.points
        ]
        return d

    def to_toml(self) -> str:
        """The mapping as a commented TOML document."""
        return _emit(self)

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write :meth:`to_toml` to ``path`` atomically; returns the path."""
        return save_mapping(self, path)

    @classmethod
    def from_dict(
        cls,
        data: AbcMapping[str, Any],
        *,
        path: str | os.PathLike[str] | None = None,
        text: str | None = None,
    ) -> Mapping:
        """Build from parsed TOML; errors are :class:`FormatError` naming the key."""
        return _from_dict(data, path, text)


def _frame_dict(f: Frame, *, source: bool) -> dict[str, Any]:
    d: dict[str, Any] = {"up": f.up, "forward": f.forward}
    if source:
        d["floor"] = f.floor
    if f.root:
        d["root"] = f.root
    return d


# --------------------------------------------------------------------------- reading


_TOP_KEYS = {"format", "source", "robot", "scale", "foot", "point", "notes"}
_SOURCE_KEYS = {"up", "forward", "floor", "root"}
_ROBOT_KEYS = {"up", "forward", "root"}
_SCALE_KEYS = {"uniform", "limbs"}
_FOOT_KEYS = {"robot", "source"}
_POINT_KEYS = {
    "source",
    "body",
    "site",
    "position_weight",
    "orientation_weight",
    "offset",
    "limb",
    "segment",
}


def _line_of(text: str | None, header: str | None, index: int, key: str | None) -> int | None:
    """Best-effort 1-based line of ``key`` inside the ``index``-th ``[header]`` /
    ``[[header]]`` table (or of the header itself when ``key`` is None)."""
    if text is None:
        return None
    lines = text.splitlines()
    start = 0
    if header is not None:
        pat = re.compile(r"^\s*\[\[?\s*" + re.escape(header) + r"\s*\]\]?\s*(#.*)?$")
        hits = [i for i, ln in enumerate(lines) if pat.match(ln)]
        if index >= len(hits):
            return None
        start = hits[index]
        if key is None:
            return start + 1
    kpat = re.compile(r"^\s*" + re.escape(key or "") + r"\s*=")
    for i in range(start + (1 if header is not None else 0), len(lines)):
        if header is not None and i > start and re.match(r"^\s*\[", lines[i]):
            break
        if kpat.match(lines[i]):
            return i + 1
    return start + 1 if header is not None else None


def _from_dict(data: AbcMapping[str, Any], path: Any, text: str | None) -> Mapping:
    def fail(msg: str, header: str | None = None, index: int = 0, key: str | None = None):
        raise FormatError(msg, path=path, line=_line_of(text, header, index, key))

    def table(name: str) -> dict[str, Any]:
        v = data.get(name, {})
        if not isinstance(v, dict):
            fail(f"key '{name}': expected a table, got {type(v).__name__}", None, 0, name)
        return v

    def unknown(
        d: AbcMapping[str, Any], allowed: set[str], where: str, header: str | None, index: int = 0
    ) -> None:
        for k in d:
            if k not in allowed:
                fail(
                    f"unknown key '{where}{k}' (allowed: {sorted(allowed)})",
                    header,
                    index,
                    k,
                )

    unknown(data, _TOP_KEYS, "", None)
    fmt = data.get("format", MAP_FORMAT)
    if fmt != MAP_FORMAT:
        fail(f"key 'format': expected {MAP_FORMAT!r}, got {fmt!r}", None, 0, "format")

    def build(
        factory: Any, header: str | None, index: int, key: str | None, where: str, **kw: Any
    ) -> Any:
        try:
            return factory(**kw)
        except MappingError as e:
            fail(f"{where}: {e}", header, index, key)

    src = table("source")
    unknown(src, _SOURCE_KEYS, "source.", "source")
    rob = table("robot")
    unknown(rob, _ROBOT_KEYS, "robot.", "robot")
    sca = table("scale")
    unknown(sca, _SCALE_KEYS, "scale.", "scale")
    source = build(
        Frame,
        "source",
        0,
        None,
        "table 'source'",
        up=src.get("up", "+Z"),
        forward=src.get("forward", "auto"),
        floor=src.get("floor", "auto"),
        root=src.get("root", ""),
    )
    robot = build(
        Frame,
        "robot",
        0,
        None,
        "table 'robot'",
        up=rob.get("up", "+Z"),
        forward=rob.get("forward", "+X"),
        root=rob.get("root", ""),
    )
    scale = build(
        ScaleSpec,
        "scale",
        0,
        None,
        "table 'scale'",
        uniform=sca.get("uniform", "auto"),
        limbs=sca.get("limbs", "auto"),
    )

    feet_raw = data.get("foot", [])
    if not isinstance(feet_raw, list):
        fail("key 'foot': expected an array of tables [[foot]]", None, 0, "foot")
    feet = []
    for i, f in enumerate(feet_raw):
        if not isinstance(f, dict):
            fail(f"foot[{i}]: expected a table", "foot", i)
        unknown(f, _FOOT_KEYS, f"foot[{i}].", "foot", i)
        for k in ("robot", "source"):
            if k not in f:
                fail(f"foot[{i}]: missing key '{k}'", "foot", i)
        s = f["source"]
        if isinstance(s, str):
            s = [s]
        if not isinstance(s, list):
            fail(f"key 'foot[{i}].source': expected a list of names", "foot", i, "source")
        feet.append(build(Foot, "foot", i, None, f"foot[{i}]", robot=f["robot"], source=tuple(s)))

    pts_raw = data.get("point", [])
    if not isinstance(pts_raw, list) or not pts_raw:
        fail("key 'point': expected at least one [[point]] table", None, 0, "point")
    points = []
    for i, p in enumerate(pts_raw):
        if not isinstance(p, dict):
            fail(f"point[{i}]: expected a table", "point", i)
        unknown(p, _POINT_KEYS, f"point[{i}].", "point", i)
        if "source" not in p:
            fail(f"point[{i}]: missing key 'source'", "point", i)
        has_b, has_s = "body" in p, "site" in p
        if has_b == has_s:
            fail(f"point[{i}]: give exactly one of 'body' or 'site'", "point", i)
        kind = "body" if has_b else "site"
        for k in ("position_weight", "orientation_weight"):
            if k in p and (isinstance(p[k], bool) or not isinstance(p[k], (int, float))):
                fail(f"key 'point[{i}].{k}': expected a number >= 0, got {p[k]!r}", "point", i, k)
        off = p.get("offset", [0.0, 0.0, 0.0])
        if (
            not isinstance(off, list)
            or len(off) != 3
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in off)
        ):
            fail(
                f"key 'point[{i}].offset': expected 3 numbers (m), got {off!r}",
                "point",
                i,
                "offset",
            )
        points.append(
            build(
                PointMap,
                "point",
                i,
                None,
                f"point[{i}]",
                source=p["source"],
                robot=p[kind],
                kind=kind,
                position_weight=p.get("position_weight", 1.0),
                orientation_weight=p.get("orientation_weight", 0.0),
                offset=off,
                limb=p.get("limb", ""),
                segment=p.get("segment", "scaled"),
            )
        )
    notes = data.get("notes", [])
    if not isinstance(notes, list) or not all(isinstance(n, str) for n in notes):
        fail("key 'notes': expected a list of strings", None, 0, "notes")
    try:
        return Mapping(tuple(points), tuple(feet), source, robot, scale, tuple(notes))
    except MappingError as e:
        raise FormatError(str(e), path=path) from None


def load_mapping(path: str | os.PathLike[str]) -> Mapping:
    """Read a mapping TOML file.

    Raises
    ------
    FormatError
        Missing file, TOML syntax errors (with the line), unknown or mistyped keys
        (naming the key, e.g. ``point[3].position_weight``).
    """
    p = Path(path)
    if not p.is_file():
        raise FormatError("no such mapping file", path=p)
    text = p.read_text(encoding="utf-8")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        m = re.search(r"line (\d+)", str(e))
        line = int(m.group(1)) if m else None
        raise FormatError(f"invalid TOML: {e}", path=p, line=line) from None
    return _from_dict(data, p, text)


def save_mapping(mapping: Mapping, path: str | os.PathLike[str]) -> Path:
    """Write ``mapping`` as commented TOML, atomically; returns the path."""
    target = Path(path)
    with atomic_path(target) as tmp:
        tmp.write_text(mapping.to_toml(), encoding="utf-8")
    return target


# --------------------------------------------------------------------------- writing


def _val(v: Any) -> str:
    """A TOML value for the small set of types a mapping holds."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # JSON escapes are valid TOML basic strings
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        f = float(v)
        r = repr(round(f, 6)) if abs(f) < 1e6 else repr(f)
        return r if ("." in r or "e" in r or "inf" in r or "nan" in r) else r + ".0"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_val(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_val(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def _emit(m: Mapping) -> str:
    d = m.to_dict()
    out: list[str] = [
        "# act-phys retargeting map: which source point drives which robot point.",
        "# Edit freely; `act-phys retarget --map THIS.toml` reads it back.",
        "# Weights are per m² (positions) and per rad² (orientations); offsets are m in",
        '# the robot body\'s (or site\'s) frame; axes are "+X" ... "-Z".',
    ]
    for n in m.notes:
        for ln in str(n).splitlines():
            out.append(f"# {ln}")
    out += ["", f"format = {_val(MAP_FORMAT)}", ""]
    out += [
        "[source]",
        "# up: the loaded motion's up axis (act-phys importers already give Z-up).",
        '# forward: the source\'s facing in its rest pose, or "auto" (from left/right names',
        '# and positions). floor: floor height in the source (m) or "auto" (from the feet).',
    ]
    out += [f"{k} = {_val(v)}" for k, v in d["source"].items()]
    out += ["", "[robot]"]
    out += [f"{k} = {_val(v)}" for k, v in d["robot"].items()]
    out += [
        "",
        "[scale]",
        '# uniform: robot metres per source metre, or "auto" (fitted on leg length).',
        '# limbs: "auto" (fit per-limb length factors), "none", or { limb = factor, ... }.',
    ]
    out += [f"{k} = {_val(v)}" for k, v in d["scale"].items()]
    if d["foot"]:
        out += ["", "# Robot bodies that touch the ground, and the source points that decide when."]
    for f in d["foot"]:
        out += ["", "[[foot]]"] + [f"{k} = {_val(v)}" for k, v in f.items()]
    out += [
        "",
        "# Keypoints: a source joint or end site drives a robot body (body = ...) or site",
        "# (site = ...). limb: the length factor scaling the segment from the point's mapped",
        '# parent; segment: "scaled" (the source\'s segment, scaled) or "robot" (the robot\'s',
        "# own offset from the parent point, turned as the source joint turns: hips and",
        "# shoulders on a rigid pelvis or chest).",
    ]
    for p in d["point"]:
        out += ["", "[[point]]"] + [f"{k} = {_val(v)}" for k, v in p.items()]
    return "\n".join(out) + "\n"


def mapping_from_points(
    pairs: Iterable[tuple[str, str]] | Sequence[PointMap],
    *,
    feet: Sequence[Foot] = (),
    **kw: Any,
) -> Mapping:
    """Convenience: a mapping from ``(source, robot_body)`` pairs with default weights."""
    pts = [p if isinstance(p, PointMap) else PointMap(p[0], p[1]) for p in pairs]
    return Mapping(tuple(pts), tuple(feet), **kw)
