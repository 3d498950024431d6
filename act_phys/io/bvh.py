"""BVH (Biovision Hierarchy) motion files: reader and writer.

Reading
-------
The skeleton's joints are the file's ``ROOT`` and ``JOINT`` entries in file order (a
depth-first pre-order, so parents precede children). ``End Site`` blocks are kept apart
as :class:`~act_phys.skeleton.EndSite` objects; a joint may carry several. An end site
is named by a ``#name`` comment on its ``End Site`` line (or on the lines up to its
``{``), else ``<parent>_end``, ``<parent>_end1``, ... .

Channels: any subset of ``X/Y/Zposition`` and ``X/Y/Zrotation`` in any order on any
joint (0 to 6 channels; a 1-channel ``Zrotation`` hinge is fine). Rotation channels
compose as *intrinsic* rotations in the listed order (``Zrotation Xrotation Yrotation``
→ ``R = Rz @ Rx @ Ry``), in degrees; a missing rotation axis is a zero angle. Position
channels *replace* the joint's ``OFFSET`` as its local translation (a missing position
axis keeps the offset's component). On the root they give ``Motion.root_pos``; on other
joints they give ``Motion.translations`` (Truebones Zoo files carry them on every
joint). A root without position channels stays at its offset.

Units and axes: values are multiplied by ``scale`` (metres per file unit; guessed from
the rest height with :func:`act_phys.units.guess_scale` when not given). A Y-up file
(``up="Y"``, the default) is rotated into act-phys's Z-up world by conjugation with
``C = units.Y_UP_TO_Z_UP``: offsets and translations become ``C @ o``, every local rotation
``C @ R @ C.T``. FK positions are therefore exactly ``C`` times the file-space FK, and
zero angles still give the rest pose. Under ``C`` the file's X axis stays X, its Y
becomes Z and its Z becomes −Y, so a rotation about the file's Z by θ is a rotation
about the world Y by −θ. :attr:`Skeleton.rotation_orders` records the order in the
*converted* frame (letters Y↔Z swapped: file ``ZYX`` → ``YZX``); angles decomposed in
that order carry the sign flip on the former Z angle. ``up="Z"`` applies no rotation.
What was applied is recorded in :class:`~act_phys.skeleton.SourceInfo`.

Writing
-------
:func:`write_bvh` inverts all of this: it rotates back to Y-up (default), divides by the
skeleton's recorded scale, and writes each joint's rotation as Euler angles in its
recorded order (``ZXY`` in the file frame for skeletons without orders). The root gets
six channels; a non-root joint gets position channels when the motion's per-frame
translations differ from its offset. Joints are written depth-first (children in index
order; a joint's end sites after its child joints), so a skeleton that is topologically
but not depth-first sorted reads back with its joints (and end sites) permuted. Rest
rotations (glTF rigs) are not representable in BVH: the full local rotations are written
with the same offsets, so world positions are unchanged but the file's zero-angle pose
is not the rig's bind pose. Joint names have whitespace and the characters ``{}#``
replaced by ``_``; an end-site name is written as a ``#name`` comment only where the
reader would not regenerate it.
"""

from __future__ import annotations

import math
import os
import re
from collections import Counter
from dataclasses import dataclass, field
from decimal import Decimal, InvalidOperation
from itertools import chain
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from act_phys._atomic import atomic_path
from act_phys.errors import FormatError, InputError, MotionError, SkeletonError
from act_phys.motion import Motion
from act_phys.rotations import (
    euler_to_quat,
    matrix_to_quat,
    quat_conj,
    quat_mul,
    quat_to_euler,
)
from act_phys.skeleton import EndSite, Skeleton, SourceInfo
from act_phys.units import Y_UP_TO_Z_UP, guess_scale, unit_name

__all__ = ["format_bvh", "parse_bvh_text", "read_bvh", "write_bvh"]

_POS = {"XPOSITION": 0, "YPOSITION": 1, "ZPOSITION": 2}
_ROT = {"XROTATION": "X", "YROTATION": "Y", "ZROTATION": "Z"}
_CHANNEL_NAMES = {**{k: f"{k[0]}position" for k in _POS}, **{k: f"{k[0]}rotation" for k in _ROT}}
#: Y-up → Z-up relabels the rotation axes: file X → X, file Y → Z, file Z → −Y.
_RELABEL = str.maketrans("XYZ", "XZY")
#: The order written for skeletons that record none (file frame): Biovision's default.
DEFAULT_FILE_ORDER = "ZXY"

_Q_C = matrix_to_quat(Y_UP_TO_Z_UP)  # quaternion of C (+90° about X)
_KEYWORDS = {"OFFSET", "CHANNELS", "JOINT", "END", "ENDSITE", "ROOT", "{", "}", "MOTION"}
_TOKEN = re.compile(r"[{}]|[^\s{}]+")
_FRAMES = re.compile(r"^\s*frames\s*:?\s*(\S+)\s*$", re.IGNORECASE)
_FRAME_TIME = re.compile(r"^\s*frame\s*time\s*:?\s*(\S+)\s*$", re.IGNORECASE)


# ---------------------------------------------------------------------- parsed hierarchy


@dataclass
class _Joint:
    name: str
    parent: int
    line: int
    offset: NDArray[np.float64] | None = None
    channels: list[str] = field(default_factory=list)  # upper-case channel names


@dataclass
class _Site:
    parent: int
    line: int
    name: str | None  # from a #name comment
    offset: NDArray[np.float64] | None = None


class _Tokens:
    """Hierarchy tokens with their 1-based line numbers and the comments per line."""

    def __init__(self, lines: list[str], path: str) -> None:
        self.path = path
        self.toks: list[tuple[str, int]] = []
        self.comments: dict[int, str] = {}
        self.motion_line: int | None = None  # index into lines of the MOTION line
        for i, raw in enumerate(lines):
            code, hash_, comment = raw.partition("#")
            if hash_ and comment.strip():
                self.comments[i + 1] = comment.strip()
            words = _TOKEN.findall(code)
            if words and words[0].upper() == "MOTION":
                if len(words) > 1:
                    raise FormatError(
                        f"unexpected {words[1]!r} after MOTION (expected a new line)",
                        path=path,
                        line=i + 1,
                    )
                self.motion_line = i
                break
            self.toks.extend((w, i + 1) for w in words)
        self.pos = 0
        self.last_line = len(lines) if self.motion_line is None else self.motion_line + 1

    def peek(self) -> tuple[str, int] | None:
        return self.toks[self.pos] if self.pos < len(self.toks) else None

    def next(self, expected: str) -> tuple[str, int]:
        t = self.peek()
        if t is None:
            where = "MOTION" if self.motion_line is not None else "end of file"
            raise FormatError(
                f"unexpected {where}: expected {expected}", path=self.path, line=self.last_line
            )
        self.pos += 1
        return t

    def error(self, message: str, line: int) -> FormatError:
        return FormatError(message, path=self.path, line=line)


def _number(tok: tuple[str, int], what: str, toks: _Tokens) -> float:
    text, line = tok
    try:
        v = float(text)
    except ValueError:
        raise toks.error(f"expected a number for {what}, got {text!r}", line) from None
    if not math.isfinite(v):
        raise toks.error(f"{what} must be finite, got {text!r}", line)
    return v


def _name_after(keyword_line: int, toks: _Tokens, what: str) -> str:
    """The name following ROOT/JOINT: every token on the keyword's line up to ``{``."""
    words = []
    while True:
        t = toks.peek()
        if t is None or t[1] != keyword_line or t[0] in ("{", "}"):
            break
        words.append(toks.next("a name")[0])
    if not words:
        raise toks.error(f"{what} has no name", keyword_line)
    return " ".join(words)


def _expect_open(toks: _Tokens, what: str) -> int:
    text, line = toks.next(f"'{{' opening {what}")
    if text != "{":
        raise toks.error(f"expected '{{' opening {what}, got {text!r}", line)
    return line


def _parse_hierarchy(toks: _Tokens) -> tuple[list[_Joint], list[_Site]]:
    text, line = toks.next("HIERARCHY")
    if text.upper() != "HIERARCHY":
        raise toks.error(f"a BVH file starts with HIERARCHY, got {text!r}", line)
    text, line = toks.next("ROOT")
    if text.upper() != "ROOT":
        raise toks.error(f"expected ROOT after HIERARCHY, got {text!r}", line)
    joints: list[_Joint] = []
    sites: list[_Site] = []
    names: dict[str, int] = {}

    def open_joint(kw_line: int, parent: int, what: str) -> int:
        name = _name_after(kw_line, toks, what)
        if name in names:
            raise toks.error(
                f"duplicate joint name {name!r} (first declared on line "
                f"{joints[names[name]].line})",
                kw_line,
            )
        _expect_open(toks, f"joint {name!r}")
        names[name] = len(joints)
        joints.append(_Joint(name, parent, kw_line))
        return len(joints) - 1

    # Stack of open blocks: ("joint", index) or ("site", index).
    stack: list[tuple[str, int]] = [("joint", open_joint(line, -1, "ROOT"))]
    while stack:
        kind, idx = stack[-1]
        owner = (
            f"joint {joints[idx].name!r}"
            if kind == "joint"
            else f"End Site of {joints[sites[idx].parent].name!r}"
        )
        opened = joints[idx].line if kind == "joint" else sites[idx].line
        t = toks.peek()
        if t is None:
            where = "MOTION" if toks.motion_line is not None else "end of file"
            raise toks.error(
                f"unexpected {where}: missing '}}' closing {owner} (opened on line {opened})",
                toks.last_line,
            )
        text, line = toks.next("a keyword")
        kw = text.upper()
        if kw == "OFFSET":
            target = joints[idx] if kind == "joint" else sites[idx]
            if target.offset is not None:
                raise toks.error(f"second OFFSET in {owner}", line)
            target.offset = np.array(
                [_number(toks.next("an OFFSET value"), f"OFFSET of {owner}", toks) for _ in "xyz"]
            )
        elif kw == "CHANNELS":
            if kind == "site":
                raise toks.error("an End Site has no CHANNELS", line)
            _parse_channels(joints[idx], line, toks)
        elif kw == "JOINT":
            if kind == "site":
                raise toks.error("an End Site cannot contain a JOINT", line)
            stack.append(("joint", open_joint(line, idx, "JOINT")))
        elif kw in ("END", "ENDSITE"):
            if kind == "site":
                raise toks.error("an End Site cannot contain another End Site", line)
            if kw == "END":
                t2 = toks.next("Site")
                if t2[0].upper() != "SITE":
                    raise toks.error(f"expected 'Site' after 'End', got {t2[0]!r}", t2[1])
            brace = _expect_open(toks, "End Site")
            name = None
            for ln in range(line, brace + 1):
                if ln in toks.comments:
                    name = toks.comments[ln]
                    break
            sites.append(_Site(idx, line, name))
            stack.append(("site", len(sites) - 1))
        elif text == "}":
            target = joints[idx] if kind == "joint" else sites[idx]
            if target.offset is None:
                raise toks.error(f"{owner} has no OFFSET", line)
            stack.pop()
        elif kw == "ROOT":
            raise toks.error("a second ROOT: act-phys reads one skeleton per BVH file", line)
        elif kw in _POS or kw in _ROT:
            raise toks.error(
                f"channel {text!r} outside CHANNELS (more channels listed than declared?)", line
            )
        else:
            raise toks.error(
                f"unexpected {text!r} in {owner}: expected OFFSET, CHANNELS, JOINT, "
                "End Site or '}'",
                line,
            )
    t = toks.peek()
    if t is not None and t[0].upper() == "ROOT":
        raise toks.error("a second ROOT: act-phys reads one skeleton per BVH file", t[1])
    if t is not None:
        raise toks.error(
            f"unexpected {t[0]!r} after the hierarchy closed (expected MOTION)",
            t[1],
        )
    if toks.motion_line is None:
        raise toks.error("no MOTION section (file truncated?)", toks.last_line)
    return joints, sites


def _parse_channels(joint: _Joint, line: int, toks: _Tokens) -> None:
    if joint.channels:
        raise toks.error(f"second CHANNELS in joint {joint.name!r}", line)
    text, cline = toks.next("a channel count")
    try:
        n = int(text)
    except ValueError:
        raise toks.error(f"expected a channel count after CHANNELS, got {text!r}", cline) from None
    if not 0 <= n <= 6:
        raise toks.error(f"CHANNELS count must be 0 to 6, got {n}", cline)
    chans: list[str] = []
    for k in range(n):
        t = toks.peek()
        if t is None or t[0].upper() in _KEYWORDS:
            raise toks.error(
                f"CHANNELS declares {n} channels for joint {joint.name!r} but lists {k}",
                line,
            )
        text, cl = toks.next("a channel")
        c = text.upper()
        if c not in _POS and c not in _ROT:
            raise toks.error(
                f"unknown channel {text!r} for joint {joint.name!r}; expected one of "
                "Xposition Yposition Zposition Xrotation Yrotation Zrotation",
                cl,
            )
        if c in chans:
            raise toks.error(f"channel {text!r} repeated in joint {joint.name!r}", cl)
        chans.append(c)
    t = toks.peek()
    if t is not None and t[1] == line and (t[0].upper() in _POS or t[0].upper() in _ROT):
        raise toks.error(
            f"CHANNELS declares {n} channels for joint {joint.name!r} but lists more", line
        )
    # A joint with CHANNELS 0 is legal; mark "declared" with an empty sentinel-free list.
    joint.channels = chans


def _site_names(parents: list[str], explicit: list[str | None]) -> list[str]:
    """Names of end sites: explicit ones kept, others ``<parent>_end``, ``_end1``, ..."""
    used = {n for n in explicit if n is not None}
    out = []
    for p, n in zip(parents, explicit, strict=True):
        if n is None:
            k = 0
            while True:
                cand = f"{p}_end" if k == 0 else f"{p}_end{k}"
                if cand not in used:
                    break
                k += 1
            n = cand
            used.add(n)
        out.append(n)
    return out


# ---------------------------------------------------------------------- motion block


def _frame_rate(text: str, line: int, path: str) -> float:
    """fps from a Frame Time token, snapped to an integer rate the token rounds from.

    ``.0083333`` is 1/120 written to 7 decimals; taking 1/0.0083333 literally would give
    120.0005 fps and drift by a frame every 30 minutes of clip.
    """
    try:
        dt = float(text)
        exp = Decimal(text).as_tuple().exponent
    except (ValueError, InvalidOperation):
        raise FormatError(
            f"Frame Time must be a number, got {text!r}", path=path, line=line
        ) from None
    if not math.isfinite(dt) or dt <= 0 or not isinstance(exp, int):
        raise FormatError(
            f"Frame Time must be positive and finite, got {text!r}", path=path, line=line
        )
    fps = 1.0 / dt
    if not math.isfinite(fps):
        raise FormatError(f"Frame Time {text!r} is too small", path=path, line=line)
    n = round(fps)
    if n >= 1 and abs(1.0 / n - dt) <= 0.5 * 10.0**exp * (1 + 1e-9):
        return float(n)
    return fps


def _parse_motion(
    lines: list[str], start: int, n_channels: int, path: str
) -> tuple[NDArray[np.float64], float]:
    """Parse ``Frames``, ``Frame Time`` and the (T, C) value block after the MOTION line
    (``lines[start]``). Returns the values (file units, degrees) and the fps."""
    header: dict[str, tuple[str, int]] = {}
    i = start + 1
    while len(header) < 2:
        if i >= len(lines):
            missing = "Frames" if "frames" not in header else "Frame Time"
            raise FormatError(f"MOTION has no {missing} line (file truncated?)", path=path, line=i)
        ln = lines[i]
        i += 1
        if not ln.strip():
            continue
        m = _FRAMES.match(ln)
        key = "frames"
        if m is None:
            m = _FRAME_TIME.match(ln)
            key = "time"
        if m is None or key in header:
            raise FormatError(
                f"expected 'Frames: N' and 'Frame Time: dt' after MOTION, got {ln.strip()!r}",
                path=path,
                line=i,
            )
        header[key] = (m.group(1), i)
    ftext, fline = header["frames"]
    try:
        n_frames = int(ftext)
    except ValueError:
        raise FormatError(
            f"Frames must be an integer, got {ftext!r}", path=path, line=fline
        ) from None
    if n_frames < 0:
        raise FormatError(f"Frames must be >= 0, got {n_frames}", path=path, line=fline)
    fps = _frame_rate(*header["time"], path)

    # Data lines: every non-blank line after the header, one frame per line.
    first = i
    rows = [(first + k + 1, ln.split()) for k, ln in enumerate(lines[first:]) if ln.strip()]
    if n_channels == 0:
        # A skeleton without channels has empty frames; nothing may follow.
        if rows:
            raise FormatError(
                "the skeleton declares no channels, but MOTION holds values",
                path=path,
                line=rows[0][0],
            )
        return np.zeros((n_frames, 0)), fps
    if len(rows) < n_frames:
        raise FormatError(
            f"truncated MOTION block: Frames says {n_frames} but only {len(rows)} frame "
            "lines follow",
            path=path,
            line=len(lines) + 1 if not rows else rows[-1][0] + 1,
        )
    if len(rows) > n_frames:
        raise FormatError(
            f"Frames says {n_frames} but more frame lines follow",
            path=path,
            line=rows[n_frames][0],
        )
    counts = np.fromiter((len(r) for _, r in rows), dtype=np.int64, count=len(rows))
    bad = np.flatnonzero(counts != n_channels)
    if bad.size:
        k = int(bad[0])
        raise FormatError(
            f"frame {k} has {counts[k]} values, the hierarchy declares {n_channels} channels",
            path=path,
            line=rows[k][0],
        )
    flat = list(chain.from_iterable(r for _, r in rows))
    try:
        data = np.array(flat, dtype=np.float64).reshape(n_frames, n_channels)
    except ValueError:
        # Slow path only to name the offending line and value.
        for lineno, vals in rows:
            for v in vals:
                try:
                    float(v)
                except ValueError:
                    raise FormatError(
                        f"expected a number, got {v!r}", path=path, line=lineno
                    ) from None
        raise FormatError("MOTION values are not numbers", path=path, line=first + 1) from None
    finite = np.isfinite(data)
    if not finite.all():
        k, c = np.argwhere(~finite)[0]
        raise FormatError(
            f"frame {k}, value {c + 1}: {rows[k][1][c]!r} is not a finite number",
            path=path,
            line=rows[k][0],
        )
    return data, fps


# ---------------------------------------------------------------------- reader


def _check_up(up: str) -> str:
    if not isinstance(up, str) or up.upper() not in ("Y", "Z"):
        raise InputError(f"up must be 'Y' or 'Z', got {up!r}")
    return up.upper()


def _lines(text: str) -> list[str]:
    if text.startswith("\ufeff"):
        text = text[1:]
    # Split on \r\n, \r and \n only, so line numbers match what editors show.
    return text.replace("\r\n", "\n").replace("\r", "\n").split("\n")


def parse_bvh_text(
    text: str,
    path: str | os.PathLike[str] = "<string>",
    *,
    scale: float | None = None,
    up: str = "Y",
) -> Motion:
    """Parse BVH ``text`` into a :class:`Motion` (see the module docstring).

    Parameters
    ----------
    text : the whole file.
    path : the name used in error messages and recorded in ``SourceInfo``.
    scale : metres per file unit; guessed from the rest height when ``None``.
    up : the file's up axis, ``"Y"`` (converted to Z-up) or ``"Z"`` (kept).

    Raises
    ------
    FormatError
        With ``path`` and ``line`` for any malformed input.
    """
    path = str(path)
    up = _check_up(up)
    if scale is not None:
        scale = float(scale)
        if not math.isfinite(scale) or scale <= 0:
            raise InputError(f"scale must be positive and finite, got {scale}")
    lines = _lines(text)
    toks = _Tokens(lines, path)
    joints, sites = _parse_hierarchy(toks)
    assert toks.motion_line is not None
    n_channels = sum(len(j.channels) for j in joints)
    data, fps = _parse_motion(lines, toks.motion_line, n_channels, path)
    T, J = data.shape[0], len(joints)

    # File-space orders: listed rotation axes, completed with unlisted ones (zero angles);
    # joints without rotation channels take the file's most common order.
    listed = ["".join(_ROT[c] for c in j.channels if c in _ROT) for j in joints]
    full = [o for o in listed if len(o) == 3]
    common = Counter(full).most_common(1)[0][0] if full else DEFAULT_FILE_ORDER
    file_orders = []
    for o in listed:
        if not o:
            file_orders.append(common)
        else:
            file_orders.append(o + "".join(a for a in "XYZ" if a not in o))

    offsets = np.stack([j.offset for j in joints])  # type: ignore[misc]
    angles = np.zeros((T, J, 3))
    trans = np.broadcast_to(offsets, (T, J, 3)).copy()
    has_pos = np.zeros(J, dtype=bool)
    col = 0
    for jj, j in enumerate(joints):
        k = 0
        for c in j.channels:
            if c in _POS:
                trans[:, jj, _POS[c]] = data[:, col]
                has_pos[jj] = True
            else:
                angles[:, jj, k] = data[:, col]
                k += 1
            col += 1
    q = np.empty((T, J, 4))
    for order in set(file_orders):
        sel = [jj for jj, o in enumerate(file_orders) if o == order]
        q[:, sel] = euler_to_quat(angles[:, sel], order, degrees=True)

    if up == "Y":
        C = Y_UP_TO_Z_UP
        offsets = offsets @ C.T
        trans = trans @ C.T
        q = quat_mul(quat_mul(_Q_C, q), quat_conj(_Q_C))
        orders = tuple(o.translate(_RELABEL) for o in file_orders)
        site_offsets = [s.offset @ C.T for s in sites]  # type: ignore[union-attr]
    else:
        orders = tuple(file_orders)
        site_offsets = [s.offset for s in sites]
    site_parents = [s.parent for s in sites]
    site_names = _site_names([joints[p].name for p in site_parents], [s.name for s in sites])
    dup = [n for n, c in Counter(site_names).items() if c > 1]
    if dup:
        second = sites[[k for k, n in enumerate(site_names) if n == dup[0]][1]]
        raise FormatError(f"duplicate End Site name {dup[0]!r}", path=path, line=second.line)

    names = tuple(j.name for j in joints)
    parents = np.array([j.parent for j in joints], dtype=np.int64)
    if scale is None:
        try:
            unit_sk = Skeleton(
                names,
                parents,
                offsets,
                end_sites=tuple(
                    EndSite(n, p, o)
                    for n, p, o in zip(site_names, site_parents, site_offsets, strict=True)
                ),
            )
        except SkeletonError as e:
            raise FormatError(str(e), path=path) from None
        with np.errstate(over="ignore", invalid="ignore"):
            height = unit_sk.height
        s, unit = guess_scale(height, names=names)
        guessed = True
    else:
        s, unit, guessed = scale, unit_name(scale), False
    root_pos = trans[:, 0] * s
    translations = trans * s if has_pos[1:].any() else None
    source = SourceInfo(format="bvh", path=path, up=up, scale=s, unit=unit, scale_guessed=guessed)
    try:
        skeleton = Skeleton(
            names,
            parents,
            offsets * s,
            end_sites=tuple(
                EndSite(n, p, o * s)
                for n, p, o in zip(site_names, site_parents, site_offsets, strict=True)
            ),
            rotation_orders=orders,
            source=source,
        )
        return Motion(skeleton, fps, root_pos, q, translations, name=Path(path).stem)
    except (SkeletonError, MotionError) as e:
        # Values that parse but overflow once scaled (1e308 cm) land here.
        raise FormatError(str(e), path=path) from None


def read_bvh(path: str | os.PathLike[str], *, scale: float | None = None, up: str = "Y") -> Motion:
    """Read a BVH file into a :class:`Motion` in metres, Z-up (see the module docstring).

    Parameters
    ----------
    path : the ``.bvh`` file.
    scale : metres per file unit; guessed from the rest height when ``None`` and
        recorded with ``scale_guessed=True`` in ``motion.skeleton.source``.
    up : the file's up axis: ``"Y"`` (the BVH norm; converted to Z-up) or ``"Z"``.

    Raises
    ------
    FormatError
        For a missing, unreadable or malformed file, with its path and line.
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise FormatError(f"cannot read file: {e.strerror or e}", path=p) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        # Old exporters write Latin-1 joint names; every byte decodes there.
        text = raw.decode("latin-1")
    return parse_bvh_text(text, p, scale=scale, up=up)


# ---------------------------------------------------------------------- writer


def _clean_name(name: str) -> str:
    return re.sub(r"[\s{}#]+", "_", name.strip()) or "joint"


def format_bvh(
    motion: Motion, *, up: str = "Y", precision: int = 6, scale: float | None = None
) -> str:
    """The BVH text :func:`write_bvh` writes (see there)."""
    up = _check_up(up)
    if not isinstance(precision, int) or not 1 <= precision <= 15:
        raise InputError(f"precision must be an integer from 1 to 15, got {precision!r}")
    sk = motion.skeleton
    s = sk.source.scale if scale is None else float(scale)
    if not math.isfinite(s) or s <= 0:
        raise InputError(f"scale must be positive and finite, got {s}")
    J, T = sk.num_joints, motion.num_frames
    if sk.rotation_orders is not None:
        file_orders = [o.translate(_RELABEL) if up == "Y" else o for o in sk.rotation_orders]
    else:
        file_orders = [DEFAULT_FILE_ORDER] * J

    # Back to the file frame and units.
    Ct = Y_UP_TO_Z_UP.T if up == "Y" else np.eye(3)
    q = motion.rotations
    if up == "Y":
        q = quat_mul(quat_mul(quat_conj(_Q_C), q), _Q_C)
    offsets = sk.offsets @ Ct.T / s
    root = motion.root_pos @ Ct.T / s
    trans = None if motion.translations is None else motion.translations @ Ct.T / s
    angles = np.empty((T, J, 3))
    for order in set(file_orders):
        sel = [j for j, o in enumerate(file_orders) if o == order]
        angles[:, sel] = quat_to_euler(q[:, sel], order, degrees=True)
    pos_joints = np.zeros(J, dtype=bool)
    if motion.translations is not None and T:
        pos_joints[1:] = np.any(motion.translations[:, 1:] != sk.offsets[1:], axis=(0, 2))

    # Unique file names.
    names: list[str] = []
    taken: set[str] = set()
    for n in sk.names:
        base = c = _clean_name(n)
        k = 1
        while c in taken:
            c = f"{base}_{k}"
            k += 1
        taken.add(c)
        names.append(c)

    # End sites in the order the reader will meet them: a joint's sites are written after
    # its child joints (the usual layout, leaves only), so joints in post-order.
    sites = list(sk.end_sites)
    sites_of: list[list[int]] = [[] for _ in range(J)]
    for i, e in enumerate(sites):
        sites_of[e.parent].append(i)
    post: list[int] = []
    todo = [0]
    while todo:
        j = todo.pop()
        if j < 0:
            post.append(-1 - j)
            continue
        todo.append(-1 - j)
        todo.extend(reversed(sk.children[j]))
    file_sites = [i for j in post for i in sites_of[j]]
    # A #name comment only where the reader's default naming would not give the name:
    # names that are not <parent>_end<k> need one; then comment the first mismatch and
    # re-simulate, since an explicit name shifts the defaults after it.
    explicit: dict[int, str] = {}
    for i in file_sites:
        if not re.fullmatch(re.escape(names[sites[i].parent]) + r"_end\d*", sites[i].name):
            explicit[i] = sites[i].name
    while True:
        got = _site_names(
            [names[sites[i].parent] for i in file_sites], [explicit.get(i) for i in file_sites]
        )
        wrong = [
            i
            for i, g in zip(file_sites, got, strict=True)
            if g != sites[i].name and i not in explicit
        ]
        if not wrong:
            break
        explicit[wrong[0]] = sites[wrong[0]].name
    for i, n in explicit.items():
        # A comment is one line, read back stripped.
        explicit[i] = " ".join(n.split()) or n

    f = f"{{:.{precision}f}}"

    def vec(v: NDArray[np.float64]) -> str:
        return " ".join(f.format(float(x) + 0.0) for x in v)

    out = ["HIERARCHY"]
    columns: list[NDArray[np.float64]] = []
    # Depth-first, children in index order: the nesting BVH needs.
    stack: list[tuple[int, int]] = [(0, 0)]  # (joint, depth); closing marked by -1 - joint
    while stack:
        j, d = stack.pop()
        ind = "\t" * d
        if j < 0:
            for i in sites_of[-1 - j]:
                comment = f" #{explicit[i]}" if i in explicit else ""
                out.append(f"{ind}\tEnd Site{comment}")
                out.append(f"{ind}\t{{")
                out.append(f"{ind}\t\tOFFSET {vec(sites[i].offset @ Ct.T / s)}")
                out.append(f"{ind}\t}}")
            out.append(f"{ind}}}")
            continue
        out.append(f"{ind}{'ROOT' if j == 0 else 'JOINT'} {names[j]}")
        out.append(f"{ind}{{")
        out.append(f"{ind}\tOFFSET {vec(offsets[j])}")
        rot = " ".join(f"{a}rotation" for a in file_orders[j])
        if j == 0:
            out.append(f"{ind}\tCHANNELS 6 Xposition Yposition Zposition {rot}")
            columns.append(root)
        elif pos_joints[j]:
            out.append(f"{ind}\tCHANNELS 6 Xposition Yposition Zposition {rot}")
            assert trans is not None
            columns.append(trans[:, j])
        else:
            out.append(f"{ind}\tCHANNELS 3 {rot}")
        columns.append(angles[:, j])
        stack.append((-1 - j, d))
        stack.extend((c, d + 1) for c in reversed(sk.children[j]))
    # Columns were appended in visiting order, which is the file's joint order.
    out.append("MOTION")
    out.append(f"Frames: {T}")
    out.append(f"Frame Time: {1.0 / motion.fps:.12g}")
    if T:
        data = np.concatenate(columns, axis=1) + 0.0  # + 0.0 turns -0.0 into 0.0
        row = " ".join([f"%.{precision}f"] * data.shape[1])
        out.extend(row % tuple(r) for r in data.tolist())
    return "\n".join(out) + "\n"


def write_bvh(
    motion: Motion,
    path: str | os.PathLike[str],
    *,
    up: str = "Y",
    precision: int = 6,
    scale: float | None = None,
) -> None:
    """Write ``motion`` as a BVH file (atomically).

    Parameters
    ----------
    motion : the clip; its skeleton's ``rotation_orders`` choose each joint's Euler order.
    path : the ``.bvh`` file to write.
    up : the file's up axis: ``"Y"`` (rotate back from Z-up; the BVH norm) or ``"Z"``.
    precision : decimals written for every value (file units and degrees).
    scale : metres per file unit; default the skeleton's recorded ``source.scale``
        (so a file read with a guessed unit is written back in that unit).
    """
    text = format_bvh(motion, up=up, precision=precision, scale=scale)
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8", newline="\n")
