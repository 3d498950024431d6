"""The check report: per-frame series, a summary, the thresholds used, and its JSON form.

:func:`act_phys.check` returns a :class:`Report`. It is a frozen record of what every
check family found (:class:`~act_phys.checks.base.FamilyResult`), plus what the numbers
are relative to: frames and fps, the character's scale, the floor and how it was
chosen, the preset, and the model.

JSON schema (``schema_version`` "1.1"; :data:`REPORT_JSON_SCHEMA` is the same as a JSON
Schema document)::

    {
      "schema_version": "1.1",
      "tool": {"name": "act-phys", "version": str},
      "source": {...},                 # what was checked (path, clip), may be empty
      "frames": int, "fps": float, "preset": "default" | "gmd" | "physdiff",
      "floor": {"height_m": float, "mode": "default" | "given" | "auto"},
      "model": {"nq", "nv", "nbody", "njnt", "ngeom": int, "mass_kg": float,
                "scale_m": float, "scale_source": str,
                "contact_bodies": [str], "contact_source": str},
      "summary": {name: number | null},   # see below
      "thresholds": {family: {name: number}},
      "families": {family: {"summary": {...}, "thresholds": {...}, "details": {...},
                            "series": {name: nested lists, first axis = frame}}}
    }

``summary`` always holds (``null`` where a metric does not apply or its family did not
run): ``frames``, ``fps``, ``scale_m``, ``foot_skating_mm`` (mean horizontal slide per
in-contact body-frame, mm/frame), ``foot_skating_ratio`` (share of frames with an
in-contact body sliding faster than the skate speed, 0..1), ``floating_mm`` (mean over
frames of the unsupported, non-ballistic gap, mm), ``penetration_max_mm``,
``penetration_frames_pct`` (0..100), ``self_penetration_max_mm``,
``self_penetration_frames_pct``, ``joint_limit_max_deg``, ``joint_limit_frames_pct``,
``residual_force_ratio_mean``, ``residual_force_ratio_p95`` (of body weight),
``jerk``, ``track_error_mm``, ``mpjpe_mm``; plus every other scalar the families report
(e.g. ``penetration_mean_mm``, ``floating_frames_pct``, ``gmd_skate_ratio``,
``physdiff_phys_err_mm``). Units are in the key's suffix: ``_mm``, ``_deg``, ``_pct``
(percent), ``_m``, ``_mps``; ``_ratio`` is a fraction.

Non-finite numbers are written as ``null``; boolean series as ``true``/``false``.

Versions. "1.1" adds fields and keeps every "1.0" field (so 1.0 reports still load):
``ground`` series ``com_acc_z`` and thresholds ``ballistic_residual_m``,
``ballistic_noise_m``, ``ballistic_window_s``; ``self_penetration`` series ``pair_depth``
(T, P) named by ``details["columns"]``; ``contact`` series ``slide_velocity`` (T, B, 2);
``smoothness`` series ``jitter`` (per-frame flag) and ``jitter_local_mm``, summary
``jitter_frames_pct``, thresholds ``jitter_tolerance_m``/``_rel``,
``jitter_filter_frames``, ``jitter_flag_window_frames`` (``jitter_window_s`` and
``jitter_window_frames`` are gone with the old filter); ``dynamics`` threshold
``contact_height_m`` always present and detail ``support_region``.
"""

from __future__ import annotations

import json
import math
import operator
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from numpy.typing import NDArray

from act_phys._atomic import atomic_path
from act_phys.errors import FormatError, InputError

if TYPE_CHECKING:
    from act_phys.checks.base import FamilyResult

__all__ = [
    "READABLE_VERSIONS",
    "REPORT_JSON_SCHEMA",
    "SCHEMA_VERSION",
    "SUMMARY_KEYS",
    "Gate",
    "Report",
    "comparison_series",
    "parse_gate",
    "plot_comparison",
]

SCHEMA_VERSION = "1.1"
#: Schema versions :meth:`Report.from_dict` reads.
READABLE_VERSIONS = ("1.0", "1.1")

#: Keys every report's summary holds (``None`` where not applicable).
SUMMARY_KEYS = (
    "frames",
    "fps",
    "scale_m",
    "foot_skating_mm",
    "foot_skating_ratio",
    "floating_mm",
    "penetration_max_mm",
    "penetration_frames_pct",
    "self_penetration_max_mm",
    "self_penetration_frames_pct",
    "joint_limit_max_deg",
    "joint_limit_frames_pct",
    "residual_force_ratio_mean",
    "residual_force_ratio_p95",
    "jerk",
    "track_error_mm",
    "mpjpe_mm",
)

_NUM_OR_NULL = {"type": ["number", "null"]}

#: The report's JSON form as a JSON Schema (draft 2020-12) document.
REPORT_JSON_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "act-phys check report",
    "type": "object",
    "required": [
        "schema_version",
        "tool",
        "frames",
        "fps",
        "preset",
        "floor",
        "model",
        "summary",
        "thresholds",
        "families",
    ],
    "properties": {
        "schema_version": {"const": SCHEMA_VERSION},
        "tool": {
            "type": "object",
            "required": ["name", "version"],
            "properties": {"name": {"const": "act-phys"}, "version": {"type": "string"}},
        },
        "source": {"type": "object"},
        "frames": {"type": "integer", "minimum": 1},
        "fps": {"type": "number", "exclusiveMinimum": 0},
        "preset": {"enum": ["default", "gmd", "physdiff"]},
        "floor": {
            "type": "object",
            "required": ["height_m", "mode"],
            "properties": {
                "height_m": {"type": "number"},
                "mode": {"enum": ["default", "given", "auto"]},
            },
        },
        "model": {
            "type": "object",
            "required": [
                "nq",
                "nv",
                "nbody",
                "njnt",
                "ngeom",
                "mass_kg",
                "scale_m",
                "scale_source",
                "contact_bodies",
                "contact_source",
            ],
            "properties": {
                "nq": {"type": "integer"},
                "nv": {"type": "integer"},
                "nbody": {"type": "integer"},
                "njnt": {"type": "integer"},
                "ngeom": {"type": "integer"},
                "mass_kg": {"type": "number"},
                "scale_m": {"type": "number", "exclusiveMinimum": 0},
                "scale_source": {"type": "string"},
                "contact_bodies": {"type": "array", "items": {"type": "string"}},
                "contact_source": {"type": "string"},
            },
        },
        "summary": {
            "type": "object",
            "required": list(SUMMARY_KEYS),
            "properties": {
                **{k: _NUM_OR_NULL for k in SUMMARY_KEYS},
                "frames": {"type": "integer"},
                "fps": {"type": "number"},
                "scale_m": {"type": "number"},
            },
            "additionalProperties": _NUM_OR_NULL,
        },
        "thresholds": {
            "type": "object",
            "additionalProperties": {"type": "object", "additionalProperties": _NUM_OR_NULL},
        },
        "families": {
            "type": "object",
            "additionalProperties": {
                "type": "object",
                "required": ["summary", "thresholds", "details", "series"],
                "properties": {
                    "summary": {"type": "object", "additionalProperties": _NUM_OR_NULL},
                    "thresholds": {"type": "object", "additionalProperties": _NUM_OR_NULL},
                    "details": {"type": "object"},
                    "series": {"type": "object", "additionalProperties": {"type": "array"}},
                },
            },
        },
    },
}


# ---------------------------------------------------------------------- json helpers


def _clean(x: Any) -> Any:
    """JSON-ready copy: numpy to Python, non-finite floats to None."""
    if isinstance(x, Mapping):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, np.ndarray):
        if x.dtype == bool:
            return x.tolist()
        if np.issubdtype(x.dtype, np.integer):
            return x.tolist()
        a = np.asarray(x, dtype=np.float64)
        if np.all(np.isfinite(a)):
            return a.tolist()
        obj = a.astype(object)
        obj[~np.isfinite(a)] = None
        return obj.tolist()
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        v = float(x)
        return v if math.isfinite(v) else None
    return x


def _array(x: Any) -> NDArray:
    """Series from JSON lists: None back to NaN."""
    a = np.asarray(x, dtype=object)
    if a.size and all(isinstance(v, bool) for v in a.ravel()):
        return a.astype(bool)
    if a.size and all(isinstance(v, int) and not isinstance(v, bool) for v in a.ravel()):
        return a.astype(np.int64)
    out = np.array([np.nan if v is None else v for v in a.ravel()], dtype=np.float64)
    return out.reshape(a.shape)


# ---------------------------------------------------------------------- gates

_OPS = {
    ">": operator.gt,
    ">=": operator.ge,
    "<": operator.lt,
    "<=": operator.le,
    "==": operator.eq,
    "!=": operator.ne,
}
_GATE = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(>=|<=|==|!=|>|<)\s*(\S+)\s*$")


@dataclass(frozen=True)
class Gate:
    """A failure condition on a summary metric: ``metric op value``."""

    metric: str
    op: str
    value: float

    def __str__(self) -> str:
        return f"{self.metric}{self.op}{self.value:g}"

    def fails(self, summary: Mapping[str, Any]) -> bool:
        """True when the metric satisfies the failure condition (``None`` never fails)."""
        v = summary.get(self.metric)
        if v is None:
            return False
        return bool(_OPS[self.op](float(v), self.value))


def parse_gate(text: str) -> Gate:
    """Parse ``"penetration_max_mm>20"`` (ops: > >= < <= == !=)."""
    mt = _GATE.match(text)
    if not mt:
        raise InputError(
            f"cannot parse gate {text!r}; expected METRIC OP NUMBER, e.g. 'penetration_max_mm>20'"
        )
    try:
        value = float(mt.group(3))
    except ValueError:
        raise InputError(f"gate {text!r}: {mt.group(3)!r} is not a number") from None
    return Gate(mt.group(1), mt.group(2), value)


# ---------------------------------------------------------------------- report


@dataclass(frozen=True, eq=False)
class Report:
    """What the checks found on one motion (see the module docstring for the JSON form).

    Attributes
    ----------
    frames : T
    fps : frames per second
    preset : "default", "gmd" or "physdiff"
    floor : {"height_m": float, "mode": "default" | "given" | "auto"}
    model : model facts, scale and contact bodies (see the schema)
    summary : scalar metrics (``SUMMARY_KEYS`` always present)
    families : family name -> :class:`FamilyResult` (per-frame series, own summary,
        thresholds, details)
    source : what was checked (path, clip), free-form
    """

    frames: int
    fps: float
    preset: str
    floor: Mapping[str, Any]
    model: Mapping[str, Any]
    summary: Mapping[str, Any]
    families: Mapping[str, FamilyResult]
    source: Mapping[str, Any] = field(default_factory=dict)
    schema_version: str = SCHEMA_VERSION

    def __post_init__(self) -> None:
        missing = [k for k in SUMMARY_KEYS if k not in self.summary]
        if missing:
            raise InputError(f"report summary lacks {missing}")

    # ------------------------------------------------------------------ access

    @property
    def thresholds(self) -> dict[str, dict[str, float]]:
        """Family name -> the thresholds it used (SI units)."""
        return {n: dict(f.thresholds) for n, f in self.families.items()}

    @property
    def series(self) -> dict[str, NDArray]:
        """``"family.name"`` -> per-frame array (first axis the frame)."""
        return {f"{n}.{k}": v for n, f in self.families.items() for k, v in f.series.items()}

    def __getitem__(self, key: str) -> Any:
        """A summary metric by name."""
        return self.summary[key]

    def gate(self, gates: Sequence[str | Gate]) -> list[str]:
        """The failing gates, each as ``"metric = value op threshold"``.

        An unknown metric raises :class:`InputError` listing the known ones.
        """
        out = []
        for g in gates:
            gate = parse_gate(g) if isinstance(g, str) else g
            if gate.metric not in self.summary:
                raise InputError(
                    f"unknown metric {gate.metric!r} in gate {str(g)!r}; "
                    f"metrics: {sorted(self.summary)}"
                )
            if gate.fails(self.summary):
                out.append(
                    f"{gate.metric} = {self.summary[gate.metric]:.6g} {gate.op} {gate.value:g}"
                )
        return out

    # ------------------------------------------------------------------ json

    def to_dict(self, *, series: bool = True) -> dict[str, Any]:
        """The JSON-ready dict (``series=False`` leaves the per-frame arrays out)."""
        from act_phys import __version__

        fams = {}
        for n, f in self.families.items():
            fams[n] = {
                "summary": _clean(f.summary),
                "thresholds": _clean(f.thresholds),
                "details": _clean(f.details),
                "series": _clean(dict(f.series)) if series else {},
            }
        return {
            "schema_version": self.schema_version,
            "tool": {"name": "act-phys", "version": __version__},
            "source": _clean(self.source),
            "frames": int(self.frames),
            "fps": float(self.fps),
            "preset": self.preset,
            "floor": _clean(self.floor),
            "model": _clean(self.model),
            "summary": _clean(self.summary),
            "thresholds": _clean(self.thresholds),
            "families": fams,
        }

    def to_json(
        self, path: str | os.PathLike[str] | None = None, *, series: bool = True, indent: int = 1
    ) -> str:
        """The report as JSON text; also written atomically to ``path`` when given."""
        text = json.dumps(self.to_dict(series=series), indent=indent, allow_nan=False)
        if path is not None:
            with atomic_path(path) as tmp:
                tmp.write_text(text + "\n", encoding="utf-8")
        return text

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Report:
        """Rebuild a report from :meth:`to_dict` output (series as float/bool/int arrays)."""
        from act_phys.checks.base import FamilyResult

        try:
            if d.get("schema_version") not in READABLE_VERSIONS:
                raise InputError(
                    f"report schema_version {d.get('schema_version')!r}; "
                    f"this act-phys reads {list(READABLE_VERSIONS)}"
                )
            fams = {
                n: FamilyResult(
                    name=n,
                    series={k: _array(v) for k, v in f["series"].items()},
                    summary=dict(f["summary"]),
                    thresholds=dict(f["thresholds"]),
                    details=dict(f["details"]),
                )
                for n, f in d["families"].items()
            }
            return cls(
                frames=int(d["frames"]),
                fps=float(d["fps"]),
                preset=str(d["preset"]),
                floor=dict(d["floor"]),
                model=dict(d["model"]),
                summary=dict(d["summary"]),
                families=fams,
                source=dict(d.get("source", {})),
            )
        except (KeyError, TypeError) as exc:
            raise InputError(f"not an act-phys report: missing or malformed {exc}") from None

    @classmethod
    def from_json(cls, path_or_text: str | os.PathLike[str]) -> Report:
        """Read a report from a JSON file path or JSON text."""
        p = Path(path_or_text)
        is_file = False
        try:
            is_file = p.is_file()
        except OSError:  # a long JSON string is not a path
            is_file = False
        text = p.read_text(encoding="utf-8") if is_file else str(path_or_text)
        try:
            d = json.loads(text)
        except json.JSONDecodeError as exc:
            raise FormatError(
                f"invalid JSON: {exc.msg}", path=p if is_file else None, line=exc.lineno
            ) from None
        return cls.from_dict(d)

    # ------------------------------------------------------------------ text

    def table(self) -> str:
        """A readable plain-text table of the summary, grouped by family."""
        fl = self.floor
        lines = [
            f"act-phys check: {self.frames} frames at {self.fps:g} fps "
            f"({self.frames / self.fps:.2f} s), preset {self.preset}",
            f"  scale {self.model.get('scale_m', float('nan')):.3f} m "
            f"({self.model.get('scale_source', '?')}), floor z = {fl['height_m']:+.4f} m "
            f"({fl['mode']})",
            f"  contact bodies ({self.model.get('contact_source', '?')}): "
            + (", ".join(self.model.get("contact_bodies", [])) or "none"),
            "",
        ]
        shown: set[str] = {"frames", "fps", "scale_m"}
        width = max([len(k) for k in self.summary] + [24])
        for name, fam in self.families.items():
            keys = [k for k in fam.summary if k in self.summary and k not in shown]
            if not keys:
                continue
            lines.append(f"[{name}]")
            for k in keys:
                shown.add(k)
                lines.append(f"  {k:<{width}}  {_fmt(self.summary[k])}")
            worst = _worst_line(fam)
            if worst:
                lines.append(f"  {'worst':<{width}}  {worst}")
            thr = ", ".join(f"{k}={_fmt(v)}" for k, v in fam.thresholds.items())
            if thr:
                lines.append(f"  {'thresholds':<{width}}  {thr}")
        rest = [k for k in SUMMARY_KEYS if k not in shown]
        if rest:
            lines.append("[not measured]")
            lines.append("  " + ", ".join(rest))
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.table()

    # ------------------------------------------------------------------ plot

    def plot(self, path: str | os.PathLike[str]) -> Path:
        """Plot the main per-frame series against time (matplotlib, Agg); returns path."""
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        t = np.arange(self.frames) / self.fps
        panels: list[tuple[str, FamilyResult, tuple[str, ...], float]] = []
        c = self.families.get("contact")
        if c is not None and np.asarray(c.series.get("height", np.zeros((0, 0)))).size:
            panels.append(("contact height (mm)", c, ("height",), 1000.0))
            panels.append(("slide speed (m/s)", c, ("slide_speed",), 1.0))
        g = self.families.get("ground")
        if g is not None:
            panels.append(("penetration / floating (mm)", g, ("penetration", "floating"), 1000.0))
        s = self.families.get("self_penetration")
        if s is not None:
            panels.append(("self-penetration (mm)", s, ("depth",), 1000.0))
        j = self.families.get("joint_limits")
        if j is not None:
            panels.append(("joint-limit excess (deg)", j, ("max_excess_deg",), 1.0))
        d = self.families.get("dynamics")
        if d is not None and "residual_force_ratio" in d.series:
            panels.append(("residual force / mg", d, ("residual_force_ratio",), 1.0))
        if not panels:
            raise InputError("nothing to plot: the report has no per-frame series")
        fig, axes = plt.subplots(len(panels), 1, figsize=(9, 1.9 * len(panels)), sharex=True)
        axes = np.atleast_1d(axes)
        for ax, (title, fam, keys, k) in zip(axes, panels, strict=True):
            columns = cast(Mapping[str, Any], dict(fam.details).get("columns") or {})
            for key in keys:
                y = np.asarray(fam.series[key], dtype=np.float64) * k
                if y.shape[0] != t.shape[0]:
                    continue
                labels = columns.get(key)
                if y.ndim == 2:
                    for i in range(y.shape[1]):
                        ax.plot(t, y[:, i], lw=0.8, label=labels[i] if labels else None)
                else:
                    ax.plot(t, y, lw=0.8, label=key if len(keys) > 1 else None)
            ax.set_ylabel(title, fontsize=8)
            ax.ticklabel_format(axis="y", useOffset=False)
            ax.grid(alpha=0.3)
            handles, _ = ax.get_legend_handles_labels()
            if handles and len(handles) <= 8:
                ax.legend(fontsize=6, loc="upper right")
        axes[-1].set_xlabel("time (s)")
        fig.tight_layout()
        out = Path(path)
        with atomic_path(out) as tmp:
            fig.savefig(tmp, dpi=110)
        plt.close(fig)
        return out


# ====================================================================== comparison

#: Panels of :func:`plot_comparison`: (series key of :func:`comparison_series`, y label,
#: summary keys quoted in the panel title with their units).
COMPARISON_PANELS: tuple[tuple[str, str, tuple[tuple[str, str], ...]], ...] = (
    (
        "lowest_mm",
        "lowest point (mm)",
        (("penetration_max_mm", "penetration max, mm"), ("floating_mm", "floating, mm")),
    ),
    (
        "slide_mm",
        "contact slide (mm/frame)",
        (("foot_skating_mm", "foot skating, mm/frame"),),
    ),
    (
        "self_penetration_mm",
        "self-penetration (mm)",
        (("self_penetration_max_mm", "self-penetration max, mm"),),
    ),
    (
        "joint_limit_deg",
        "joint-limit excess (deg)",
        (("joint_limit_max_deg", "joint-limit excess max, deg"),),
    ),
    ("track_error_mm", "track error (mm)", (("track_error_mm", "track error, mm"),)),
    ("jitter_mm", "jitter (mm)", (("jitter_mm", "jitter, mm"),)),
    (
        "residual_force_ratio",
        "residual force / weight",
        (("residual_force_ratio_mean", "residual force, mean of weight"),),
    ),
)


def comparison_series(report: Report) -> dict[str, NDArray[np.float64]]:
    """(T,) per-frame series of ``report`` that compare across motions of one body, each
    present only when its family ran:

    - ``lowest_mm``: the lowest geometry's height above the floor, mm (negative below:
      its minimum is minus ``penetration_max_mm`` when something is in the floor);
    - ``slide_mm``: the largest horizontal slide of a contact body that is in contact,
      mm/frame (NaN where none is; its maximum is ``foot_skating_max_mm``);
    - ``self_penetration_mm``: the deepest self-penetration, mm;
    - ``joint_limit_deg``: the largest joint-limit excess, degrees;
    - ``track_error_mm``: the mean track error over the observed tracks, mm;
    - ``jitter_mm``: the local jitter amplitude, mm;
    - ``residual_force_ratio``: the force no contact can supply, over body weight.
    """
    out: dict[str, NDArray[np.float64]] = {}
    fam = report.families

    def get(family: str, key: str) -> NDArray[np.float64] | None:
        f = fam.get(family)
        if f is None or key not in f.series:
            return None
        a = np.asarray(f.series[key], dtype=np.float64)
        return a if a.shape[:1] == (report.frames,) else None

    low = get("ground", "lowest_height")
    if low is not None:
        out["lowest_mm"] = 1000.0 * low
    speed, contact = get("contact", "slide_speed"), get("contact", "in_contact")
    if speed is not None and contact is not None and speed.ndim == 2 and speed.shape[1]:
        slide = np.where(contact > 0.5, speed / report.fps * 1000.0, -np.inf).max(axis=1)
        out["slide_mm"] = np.where(np.isfinite(slide), slide, np.nan)
    for key, family, name, k in (
        ("self_penetration_mm", "self_penetration", "depth", 1000.0),
        ("joint_limit_deg", "joint_limits", "max_excess_deg", 1.0),
        ("track_error_mm", "track_fidelity", "track_error_mm", 1.0),
        ("jitter_mm", "smoothness", "jitter_local_mm", 1.0),
        ("residual_force_ratio", "dynamics", "residual_force_ratio", 1.0),
    ):
        a = get(family, name)
        if a is not None and a.ndim == 1:
            out[key] = k * a
    return out


def plot_comparison(
    reports: Mapping[str, Report],
    path: str | os.PathLike[str],
    *,
    title: str | None = None,
) -> Path:
    """Plot the per-frame series of several reports on one motion's frames, one line
    per report (``reports``: label -> report, e.g. ``{"input": before, "refined":
    after}``), a panel per series of :func:`comparison_series` that any report has
    and that is not zero in all of them (those are listed in a line at the bottom);
    each panel's title quotes the summary metrics in the reports' order. Written
    atomically (matplotlib, Agg); the format follows the suffix. Returns ``path``.

    Raises :class:`~act_phys.errors.InputError` for no reports, reports of different
    frame counts or frame rates, or nothing to plot.
    """
    items = list(reports.items())
    if not items:
        raise InputError("plot_comparison needs at least one report")
    T, fps = items[0][1].frames, items[0][1].fps
    for label, r in items[1:]:
        if r.frames != T or not math.isclose(r.fps, fps):
            raise InputError(
                f"report {label!r} has {r.frames} frames at {r.fps:g} fps, "
                f"report {items[0][0]!r} {T} at {fps:g}: not the same motion's frames"
            )
    series = [(label, comparison_series(r), r.summary) for label, r in items]

    def quote(quoted: tuple[tuple[str, str], ...]) -> str:
        return "; ".join(
            f"{name} " + " → ".join(_fmt_metric(summ.get(k)) for _, _, summ in series)
            for k, name in quoted
        )

    present = [p for p in COMPARISON_PANELS if any(p[0] in s for _, s, _ in series)]
    if not present:
        raise InputError("nothing to plot: the reports have no per-frame series")
    # A series that is zero in every report (no self-penetration before or after) gets
    # no panel, only a line at the bottom; the floor height always gets one.
    panels, zero = [], []
    for p in present:
        vals = [np.nan_to_num(s[p[0]]) for _, s, _ in series if p[0] in s]
        if p[0] != "lowest_mm" and all(np.all(np.abs(v) <= 1e-12) for v in vals):
            zero.append(p)
        else:
            panels.append(p)

    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    t = np.arange(T) / fps
    height = 1.75 * len(panels) + 0.4 + (0.3 if zero else 0.0)
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, height), sharex=True)
    axes = np.atleast_1d(axes)
    for ax, (key, ylabel, quoted) in zip(axes, panels, strict=True):
        for label, s, _ in series:
            if key in s:
                ax.plot(t, s[key], lw=0.9, label=label)
        if key == "lowest_mm":
            ax.axhline(0.0, color="k", lw=0.6)
        ax.set_title(quote(quoted), fontsize=8, loc="left")
        ax.set_ylabel(ylabel, fontsize=8)
        ax.ticklabel_format(axis="y", useOffset=False)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("time (s)")
    if zero:
        text = "zero in every frame: " + "; ".join(quote(p[2]) for p in zero)
        fig.text(0.01, 0.005, text, fontsize=8, va="bottom")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0.0, 0.03 if zero else 0.0, 1.0, 1.0))
    out = Path(path)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return out


def _fmt_metric(v: Any) -> str:
    if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
        return f"{v:.2f}" if abs(v) < 1000 else f"{v:.0f}"
    return "n/a"


def _fmt(v: Any) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return "n/a"
        return f"{v:.4g}"
    return str(v)


def _worst_line(fam: FamilyResult) -> str:
    det = fam.details or {}
    for key, label, val in (
        ("worst_bodies", "body", "max_mm"),
        ("worst_pairs", "bodies", "max_mm"),
        ("worst_joints", "joint", "max_deg"),
    ):
        items: Any = det.get(key)
        if items:
            unit = "mm" if val.endswith("mm") else "deg"
            parts = []
            for it in list(items)[:3]:
                who = it[label]
                who = "/".join(who) if isinstance(who, (list, tuple)) else who
                parts.append(f"{who} {it[val]:.3g} {unit}")
            return ", ".join(parts)
    return ""
