"""Do the checks find known artifacts? Per-frame recall/precision and magnitude error.

Run: ``python benchmarks/bench_detection.py [--quick]`` (about 30 s on one core;
``--quick`` runs the fox walk and the CMU slice only).

For each ground-truth clip (bundled glTF assets and a slice of CMU 01_01) each artifact
of :mod:`act_phys.corrupt` is injected with a known size, ``act_phys.check`` scores the
corrupted clip, and the per-frame detections of the family that should see it are
compared with the labels.

Ground-truth preparation (stated, because the raw clips are not physically clean):

1. **Floor.** Every clip is shifted vertically by the checks' own robust floor
   estimate (``floor="auto"``), making the floor z = 0 for clean and corrupted clips.
2. **Root motion.** The asset locomotion clips are *in place*: the root never moves and
   the stance feet slide backwards as on a treadmill, which the checks report as the
   skating it is (the raw clip's skating ratio is in the notes: 0.81-1.0 for the asset
   cycles). Such a clip is given, frame by frame, the horizontal root velocity that
   cancels the median velocity of its in-contact feet (the usual root-motion
   extraction from foot plants), so its median stance foot is still. The other feet of
   a quadruped, spider or snake keep their own speeds, so these ground truths still
   skate (the "clean clips" table), and some have no still stance phase to drag at all.
3. **Length.** A cycle (last pose within 1.5 median frame steps of the first; a last
   frame nearer than half a step repeats the first pose and is dropped) is looped to
   at least 16 s, so each artifact has a few hundred labelled frames: the magnitude of a
   noise is only known to ~9 % from 40 frames of a 3-d noise, whatever the estimator.

Every artifact ramps in and out over 0.1 s (3 frames at 30 fps, 12 at 120 fps).

Scoring. ``P`` are the labelled frames whose injected magnitude exceeds the check's own
tolerance for that family (a 1 mm penetration is not expected to be reported by a check
whose tolerance is 1 % of scale); labelled frames below it are "don't care" (``dc``) and
count neither way. Recall = detected ∩ P / P; precision = detected ∩ P / (detected −
don't care). ``prec*`` also sets aside the frames the same detector flags in the clean
clip (the ground truth's own artifacts); ``err`` is the relative magnitude error,
``err*`` net of the clean clip's own value. Detected frames per family:

- skate: ``contact.skating`` of the dragged body (planted — in contact, not lifting off
  or touching down — and sliding faster than the skate speed), dragged over its longest
  still stance phase (at most 0.3 s) at 3x the skate speed; magnitude: the check's
  slide velocity (``contact.slide_velocity``) integrated over the labelled frames — how
  far the contact point slid — vs the injected drag (the sum of the labels' series);
  ``err*`` integrates the difference of the check's slide velocities (corrupted −
  clean), setting aside a stance foot that already drifts in the clean clip (the drag
  translates the foot's clean pose, so this equals the drag up to the IK's tolerance:
  it checks consistency, ``err`` on a still ground truth such as CMU checks accuracy).
- penetrate: root lowered by 5 % of scale over the middle half;
  ``ground.penetration > penetration_tolerance``; magnitude: mean depth over P.
- float: root raised by 10 % of scale over the longest grounded run;
  ``ground.floating > 0``; P = labelled frames with the gap above the contact height;
  magnitude: mean gap over P. A clean flight frame (unsupported in the clean clip) that
  ends up in one unsupported run with the lifted stance, or next to a labelled frame,
  is don't-care: a 1-3 frame trot flight that runs straight into a hover cannot be told
  from the hover by its vertical dynamics.
- limit: a joint pushed 0.2 rad past its range; ``joint_limits.excess_deg`` of that
  joint > the tolerance; magnitude: mean excess over P.
- selfpen: a limb driven 3 % of scale into the trunk; ``self_penetration.depth >
  tolerance`` (the deepest pair of the frame); magnitude: mean depth over P. The row
  ``selfpen/pair`` scores only the labelled body pair, from the report's per-pair
  series ``self_penetration.pair_depth``.
- jitter: Gaussian noise on every hinge and ball joint over the middle half, its size
  (rad) set so the body positions move by 2 % of scale (RMS over bodies and
  coordinates; 4x the check's tolerance, as the other artifacts are 3-5x theirs);
  ``smoothness.jitter``; magnitude: RMS of the per-frame ``smoothness.jitter_mm`` over
  P vs the RMS displacement of the bodies actually injected. The check's filter spans 7
  frames, so the 3 frames either side of the noisy range are don't-care.

``clean%``/``clean`` are the same detector on the clean clip over all frames (share of
frames flagged) and the same magnitude statistic over the labelled frames; the "clean
clips" table gives every family's score on the ground truths: what "near zero" means,
measured.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine

import act_phys
import mjcf
from act_phys.checks import CheckContext, CheckOptions
from act_phys.checks.contact import lowest_geometry, resolve_contact_bodies, slide_velocity
from act_phys.corrupt import envelope, inject
from act_phys.errors import ActPhysError

DATA = Path(__file__).resolve().parent.parent / "examples" / "data"
CLIPS = [
    ("fox", "Walk"),
    ("fox", "Run"),
    ("horse", "Walk"),
    ("horse", "Trot"),
    ("bird", "Walk"),
    ("spider", "Walk"),
    ("snake", "Side winding"),
    ("cmu", "01_01[0:480]"),
]
QUICK = [("fox", "Walk"), ("cmu", "01_01[0:480]")]
MIN_SKATE = 6  # frames
MIN_SECONDS = 16.0  # a cycle is looped to at least this long (and at least 3 times)
JITTER_REL = 0.02  # positional jitter injected, fraction of scale (4x the check's tolerance)


@dataclass
class Clip:
    name: str
    model: Any
    qpos: np.ndarray
    fps: float
    scale: float
    prep: str


# ====================================================================== ground truth


def _free_adr(model: Any) -> int:
    import mujoco

    for j in range(model.njnt):
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            return int(model.jnt_qposadr[j])
    raise ActPhysError("model has no free joint")


def prepare(asset_name: str, clip_name: str) -> Clip:
    """Build the model and make the clip a ground truth (see the module docstring)."""
    if asset_name == "cmu":
        motion = act_phys.load(DATA / "cmu_01_01.bvh").slice(0, 480)
        built = mjcf.build(motion.skeleton, None, (motion,))
    else:
        asset = act_phys.load_asset(DATA / f"{asset_name}-animations.glb")
        motion = asset.clip(clip_name)
        built = mjcf.build(asset.skeleton, asset, tuple(asset.clips.values()))
    model = built.model
    q = np.array(built.joint_map.to_qpos(motion))
    fps = float(motion.fps)
    adr = _free_adr(model)
    notes = []
    raw = act_phys.check(model, q, fps, floor="auto")
    floor = float(raw.floor["height_m"])
    q[:, adr + 2] -= floor
    notes.append(f"floor {floor * 1000:+.1f} mm")
    # What the checks say about the clip as shipped: an in-place cycle's stance feet
    # slide back under the body, and that is skating.
    notes.append(
        f"raw: skating ratio {raw['foot_skating_ratio']:.2f}, "
        f"{raw['foot_skating_mm']:.1f} mm/contact frame"
    )
    # A cycle: the last pose within 1.5 median frame steps of the first. The glTF clips
    # are sampled from the first key time, so the last frame lies within a frame of the
    # period: it repeats the first pose (drop it) when it is nearer than half a step.
    p = motion.positions()
    step = float(np.median(np.linalg.norm(p[1:] - p[:-1], axis=-1).mean(axis=1)))
    wrap = float(np.linalg.norm(p[0] - p[-1], axis=-1).mean())
    cyclic = asset_name != "cmu" and wrap <= 1.5 * step
    if cyclic and wrap < 0.5 * step:
        q = q[:-1]
    T = len(q)
    ctx = CheckContext(model, q, fps)
    scale = ctx.scale
    bodies, _ = resolve_contact_bodies(model, None)
    if bodies.size:
        low = lowest_geometry(ctx, bodies)
        opt = CheckOptions()
        h_c = opt.absolute("contact_height", scale)
        v = slide_velocity(ctx, low)
        on = low.height <= h_c
        # In place: the median in-contact foot slides faster than the skate speed.
        if on.any() and np.median(np.linalg.norm(v[on], axis=-1)) > opt.absolute(
            "skate_speed", scale
        ):
            # Per frame, the velocity that stills the median in-contact foot (frames
            # without contact take the clip's median), integrated. Smoothing it (a
            # 0.1 s Gaussian was tried) leaves the stance feet sliding more: fewer
            # stance phases to drag, more clean skating; the 7-frame jitter filter is
            # not disturbed by the unsmoothed path (fox Walk clean 1.3 mm vs 1.0 mm).
            vel = np.tile(-np.median(v[on], axis=0), (T, 1))
            for t in range(T):
                if on[t].any():
                    vel[t] = -np.median(v[t][on[t]], axis=0)
            path = np.concatenate(([[0.0, 0.0]], np.cumsum(0.5 * (vel[1:] + vel[:-1]), 0) / fps))
            q[:, adr : adr + 2] += path
            notes.append(f"root motion {np.linalg.norm(vel.mean(axis=0)):.2f} m/s")
            if cyclic:
                per = path[-1] + 0.5 * (vel[-1] + vel[0]) / fps  # advance over one period
    if cyclic:
        if "per" not in locals():
            per = (q[-1, adr : adr + 2] - q[0, adr : adr + 2]) * (T / max(T - 1, 1))
        n = max(3, int(np.ceil(MIN_SECONDS * fps / T)))
        tiles = [q.copy() for _ in range(n)]
        for k in range(1, n):
            tiles[k][:, adr : adr + 2] += k * per
        q = np.concatenate(tiles)
        notes.append(f"cycle of {T} frames looped x{n}")
    return Clip(f"{asset_name}/{clip_name}", model, q, fps, scale, ", ".join(notes))


# ====================================================================== scoring


def _pr(det: np.ndarray, pos: np.ndarray, dc: np.ndarray) -> tuple[float, float]:
    tp = int(np.sum(det & pos))
    fp = int(np.sum(det & ~pos & ~dc))
    rec = tp / max(int(pos.sum()), 1) if pos.any() else float("nan")
    prec = tp / (tp + fp) if tp + fp else (1.0 if not pos.any() else 0.0)
    return rec, prec


def _col(family: Any, series: str, name: str) -> int:
    return list(family.details["columns"][series]).index(name)


def score(clip: Clip, art: str, report: Any, clean: Any, lab: Any, q: np.ndarray) -> list[dict]:
    """Rows of the table for one artifact."""
    f, fc = report.families, clean.families
    mask, ser = lab.mask, lab.series
    rows = []

    def row(
        kind: str, det, det_c, pos, est, true, est_c, unit, k=1.0, net_of=None, dc=None, size=None
    ):
        # Skate and jitter labels are the injected part only: err* is net of what the
        # clean clip shows over the same frames (noise adds in quadrature; slides as
        # velocity vectors, computed by the caller). The other labels are the total
        # depth / gap / excess.
        if net_of == "quadrature":
            net = np.sqrt(max(est**2 - est_c**2, 0.0))
        elif net_of is not None and not isinstance(net_of, str):
            net = float(net_of)  # computed by the caller
        else:
            net = est
        dc = (mask & ~pos) | (False if dc is None else dc & ~pos)
        rec, prec = _pr(det, pos, dc)
        # The same, ignoring frames the clean clip already flags (its own artifacts).
        _, prec_star = _pr(det, pos, dc | (det_c & ~pos))
        rows.append(
            {
                "clip": clip.name,
                "artifact": kind,
                "magnitude": size or f"{lab.magnitude * k:.3g} {unit}",
                "P": int(pos.sum()),
                "dc": int(dc.sum()),
                "recall": rec,
                "precision": prec,
                "precision_star": prec_star,
                "est": est * k,
                "true": true * k,
                "rel_err": abs(est - true) / true if true else float("nan"),
                "rel_err_star": abs(net - true) / true if true else float("nan"),
                "clean_pct": 100.0 * float(np.mean(det_c)),
                "clean_val": est_c * k,
                "unit": unit,
            }
        )

    if art == "skate":
        c, cc = f["contact"], fc["contact"]
        body = lab.details["body"]
        i = _col(c, "skating", body)
        v = c.thresholds["skate_speed_mps"]
        pos = mask & (ser * clip.fps > v)
        # The check's slide velocities integrated over the labelled frames: how far the
        # contact point slid (a still foot's capture jitter cancels out of a
        # displacement, not of a path length); net of the clean clip's own slide, the
        # difference of the two velocity vectors.
        vel = c.series["slide_velocity"][:, i]
        vel_c = cc.series["slide_velocity"][:, i]
        disp = float(np.linalg.norm(vel[mask].sum(axis=0)) / clip.fps)
        disp_c = float(np.linalg.norm(vel_c[mask].sum(axis=0)) / clip.fps)
        net = float(np.linalg.norm((vel - vel_c)[mask].sum(axis=0)) / clip.fps)
        row(
            "skate",
            c.series["skating"][:, i],
            cc.series["skating"][:, i],
            pos,
            disp,
            float(ser[mask].sum()),
            disp_c,
            "mm",
            1000.0,
            net_of=net,
        )
    elif art == "penetrate":
        g, gc = f["ground"], fc["ground"]
        tol = g.thresholds["penetration_tolerance_m"]
        pos = mask & (ser > tol)
        pen, pen_c = g.series["penetration"], gc.series["penetration"]
        row(
            "penetrate",
            pen > tol,
            pen_c > tol,
            pos,
            _mean(pen, pos),
            _mean(ser, pos),
            _mean(pen_c, pos),
            "mm",
            1000.0,
        )
    elif art == "float":
        g, gc = f["ground"], fc["ground"]
        h_c = g.thresholds["contact_height_m"]
        pos = mask & (ser > h_c)
        fl, fl_c = g.series["floating"], gc.series["floating"]
        # A clean flight that runs straight into the lifted stance (no support between)
        # is one unsupported run with it, or is fitted with a lifted neighbour: whether
        # it still is a flight is ambiguous, so such clean flight frames are don't-care.
        flight_c = ~gc.series["supported"]
        touching = np.zeros_like(mask)
        for a, b in _true_runs(~g.series["supported"]):
            if mask[a:b].any():
                touching[a:b] = True
        near = np.convolve(mask.astype(float), np.ones(3), "same") > 0
        row(
            "float",
            fl > 0,
            fl_c > 0,
            pos,
            _mean(fl, pos),
            _mean(ser, pos),
            _mean(fl_c, pos),
            "mm",
            1000.0,
            dc=flight_c & (touching | near),
        )
    elif art == "limit":
        jl, jlc = f["joint_limits"], fc["joint_limits"]
        j = _col(jl, "excess_deg", lab.joints[0])
        tol = np.radians(jl.thresholds["joint_limit_tolerance_deg"])
        pos = mask & (ser > tol)
        ex = np.radians(jl.series["excess_deg"][:, j])
        ex_c = np.radians(jlc.series["excess_deg"][:, j])
        row(
            "limit",
            ex > tol,
            ex_c > tol,
            pos,
            _mean(ex, pos),
            _mean(ser, pos),
            _mean(ex_c, pos),
            "deg",
            np.degrees(1.0),
        )
    elif art == "selfpen":
        sp, spc = f["self_penetration"], fc["self_penetration"]
        tol = sp.thresholds["self_penetration_tolerance_m"]
        pos = mask & (ser > tol)
        d, d_c = sp.series["depth"], spc.series["depth"]
        row(
            "selfpen",
            d > tol,
            d_c > tol,
            pos,
            _mean(d, pos),
            _mean(ser, pos),
            _mean(d_c, pos),
            "mm",
            1000.0,
        )
        pd = _pair_depth(sp, lab.bodies)
        pd_c = _pair_depth(spc, lab.bodies)
        row(
            "selfpen/pair",
            pd > tol,
            pd_c > tol,
            pos,
            _mean(pd, pos),
            _mean(ser, pos),
            _mean(pd_c, pos),
            "mm",
            1000.0,
        )
    elif art == "jitter":
        s, sc = f["smoothness"], fc["smoothness"]
        thr = s.thresholds["jitter_tolerance_m"] * 1000.0
        jm, jm_c = s.series["jitter_mm"], sc.series["jitter_mm"]
        # A frame next to a noisy one is no longer smooth either: the check's filter
        # (7 frames) sees a noisy frame from 3 frames away, so the frames within 3 of the
        # labelled range are don't-care.
        h = int(s.thresholds["jitter_filter_frames"]) // 2
        near = np.convolve(mask.astype(float), np.ones(2 * h + 1), "same") > 0
        realized = _displacement(clip, q)  # the positional noise actually injected
        level = ser / lab.magnitude * JITTER_REL * clip.scale * 1000.0  # positional, mm
        pos = mask & (level > thr) & np.isfinite(jm)
        row(
            "jitter",
            s.series["jitter"],
            sc.series["jitter"],
            pos,
            _rms(jm, pos) / 1000.0,
            _rms(realized * 1000.0, pos) / 1000.0,
            _rms(jm_c, pos) / 1000.0,
            "mm",
            1000.0,
            net_of="quadrature",
            dc=near,
            size=f"{JITTER_REL * clip.scale * 1000:.3g} mm",
        )
    return rows


def _true_runs(x: np.ndarray) -> list[tuple[int, int]]:
    m = np.concatenate(([False], np.asarray(x, bool), [False]))
    e = np.flatnonzero(m[1:] != m[:-1])
    return list(zip(e[0::2].tolist(), e[1::2].tolist(), strict=True))


def _mean(x: np.ndarray, sel: np.ndarray) -> float:
    return float(np.mean(x[sel])) if sel.any() else float("nan")


def _rms(x: np.ndarray, sel: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.asarray(x)[sel] ** 2))) if sel.any() else float("nan")


def _displacement(clip: Clip, q: np.ndarray) -> np.ndarray:
    """(T,) RMS over the moving bodies and coordinates of how far ``q`` moves the body
    positions from the clean clip's, m."""
    m = clip.model
    bodies = [b for b in range(1, m.nbody) if m.body_weldid[b] != 0]
    a = CheckContext(m, q, clip.fps).xpos[:, bodies]
    b = CheckContext(m, clip.qpos, clip.fps).xpos[:, bodies]
    return np.sqrt(np.mean((a - b) ** 2, axis=(1, 2)))


def _pair_depth(family: Any, bodies: Any) -> np.ndarray:
    """(T,) the report's own per-pair depth series of one body pair (0 if it never
    touches)."""
    pairs = [set(p) for p in family.details["pairs"]]
    series = family.series["pair_depth"]
    if set(bodies) not in pairs:
        return np.zeros(series.shape[0])
    return series[:, pairs.index(set(bodies))]


# ====================================================================== run


def magnitudes(clip: Clip) -> dict[str, dict[str, Any]]:
    s = clip.scale
    return {
        "skate": {},  # set per clip from the stance phase (see run_clip)
        "penetrate": {"magnitude": 0.05 * s},
        "float": {"magnitude": 0.1 * s},
        "limit": {"magnitude": 0.2},
        "selfpen": {"magnitude": 0.03 * s},
        "jitter": {"frames": None},  # magnitude set per clip (see run_clip)
    }


def run_clip(clip: Clip) -> tuple[list[dict], list[str], Any]:
    rows: list[dict] = []
    notes: list[str] = []
    clean = act_phys.check(clip.model, clip.qpos, clip.fps)
    T = len(clip.qpos)
    ramp = max(3, round(0.1 * clip.fps))  # 0.1 s: 3 frames at 30 fps, 12 at 120 fps
    sp = clean.families["self_penetration"].details["worst_pairs"][:2]
    gw = clean.families["ground"].details["worst_bodies"][:2]
    notes.append(
        f"{clip.name} clean: worst self-penetration "
        + (", ".join(f"{'/'.join(p['bodies'])} {p['max_mm']:.0f} mm" for p in sp) or "none")
        + "; worst floor penetration "
        + (", ".join(f"{b['body']} {b['max_mm']:.0f} mm" for b in gw) or "none")
    )
    opt = CheckOptions()
    for art, kw in magnitudes(clip).items():
        kw = dict(kw)
        if kw.get("frames", 0) is None:
            kw["frames"] = (T // 4, T - T // 4)
        kw.setdefault("frames", (T // 4, T - T // 4) if art not in ("skate", "float") else None)
        if art == "skate":
            # The longest stance phase, at most 0.3 s of it, dragged so that the plateau
            # slides at 3x the check's skate speed.
            try:
                probe = inject(
                    clip.model, clip.qpos, clip.fps, "skate", magnitude=1e-4 * clip.scale
                )
            except ActPhysError as exc:
                notes.append(f"{clip.name} skate: not injected ({exc})"[:300])
                continue
            a, b = probe.labels.details["phase"]
            b = min(b, a + max(round(0.3 * clip.fps), MIN_SKATE))
            v = opt.absolute("skate_speed", clip.scale)
            e = envelope(T, a, b, ramp)[a:b]
            kw.update(
                magnitude=3.0 * v * e.sum() / clip.fps,
                body=probe.labels.details["body"],
                frames=(a, b),
            )
        if art == "jitter":
            # Noise on every hinge and ball joint, its size (rad) set so that the body
            # positions move by JITTER_REL of scale (RMS over bodies and coordinates),
            # measured on a probe: small angles move the bodies linearly.
            probe = inject(clip.model, clip.qpos, clip.fps, "jitter", magnitude=0.01, seed=0, **kw)
            d0 = _rms(_displacement(clip, probe.qpos), probe.labels.mask)
            kw.update(magnitude=0.01 * JITTER_REL * clip.scale / d0)
        try:
            out = inject(clip.model, clip.qpos, clip.fps, art, seed=0, ramp=ramp, **kw)
        except ActPhysError as exc:
            notes.append(f"{clip.name} {art}: not injected ({type(exc).__name__}: {exc})"[:300])
            continue
        report = act_phys.check(clip.model, out.qpos, clip.fps)
        rows.extend(score(clip, art, report, clean, out.labels, out.qpos))
        if art == "selfpen":
            lab = out.labels
            notes.append(
                f"{clip.name} selfpen: {lab.details['limb_body']} into "
                f"{lab.details['trunk_body']}, other pairs up to "
                f"{lab.details['other_overlap_max_m'] * 1000:.1f} mm"
            )
        if art == "skate":
            notes.append(
                f"{clip.name} skate: {out.labels.details['body']} over phase "
                f"{out.labels.details['phase']} ({out.labels.details['ik']} IK)"
            )
    return rows, notes, clean


#: The clean clips' scores printed under "clean clips": (header, summary key, format).
CLEAN_COLUMNS = (
    ("skate%", "foot_skating_ratio", 100.0),
    ("pen%", "penetration_frames_pct", 1.0),
    ("pen max", "penetration_max_mm", 1.0),
    ("float%", "floating_frames_pct", 1.0),
    ("float", "floating_mm", 1.0),
    ("selfpen%", "self_penetration_frames_pct", 1.0),
    ("limit%", "joint_limit_frames_pct", 1.0),
    ("jitter", "jitter_mm", 1.0),
    ("jitter%", "jitter_frames_pct", 1.0),
)


def _clean_line(name: str, rep: Any) -> str:
    cells = []
    for _, key, k in CLEAN_COLUMNS:
        v = rep.summary.get(key)
        cells.append(_f(None if v is None else k * float(v), ".1f").rjust(8))
    scale = float(rep.summary["scale_m"])
    jit = rep.summary.get("jitter_mm")
    rel = "—" if jit is None else f"{100 * jit / 1000 / scale:.2f}"
    return f"{name:22s} " + " ".join(cells) + f" {rel:>8s}"


def _f(x: float, spec: str = ".2f") -> str:
    return "—" if x is None or not np.isfinite(x) else format(x, spec)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fox walk and CMU only")
    args = ap.parse_args()
    t0 = time.perf_counter()
    rows: list[dict] = []
    notes: list[str] = []
    preps: list[str] = []
    cleans: list[tuple[str, Any]] = []
    for asset, name in QUICK if args.quick else CLIPS:
        clip = prepare(asset, name)
        preps.append(
            f"{clip.name}: {len(clip.qpos)} frames at {clip.fps:g} fps, scale "
            f"{clip.scale:.3f} m ({clip.prep})"
        )
        r, n, clean = run_clip(clip)
        rows.extend(r)
        notes.extend(n)
        cleans.append((clip.name, clean))
    print(f"bench_detection — {machine()}")
    print(f"{time.perf_counter() - t0:.0f} s\n")
    print("ground truth:")
    for p in preps:
        print("  " + p)
    hdr = (
        f"{'clip':22s} {'artifact':13s} {'size':>10s} {'P':>4s} {'dc':>3s} {'recall':>6s} "
        f"{'prec':>5s} {'prec*':>5s} {'est':>8s} {'true':>8s} {'err':>6s} {'err*':>6s} "
        f"{'clean%':>6s} {'clean':>8s}"
    )
    print("\n" + hdr + "\n" + "-" * len(hdr))
    for r in rows:
        print(
            f"{r['clip']:22s} {r['artifact']:13s} {r['magnitude']:>10s} {r['P']:4d} "
            f"{r['dc']:3d} {_f(r['recall']):>6s} {_f(r['precision']):>5s} "
            f"{_f(r['precision_star']):>5s} {_f(r['est'], '.2f'):>8s} {_f(r['true'], '.2f'):>8s} "
            f"{_f(100 * r['rel_err'], '.1f') + '%':>6s} "
            f"{_f(100 * r['rel_err_star'], '.1f') + '%':>6s} {_f(r['clean_pct'], '.1f'):>6s} "
            f"{_f(r['clean_val'], '.2f'):>8s}"
        )
    ok = [
        r for r in rows if r["recall"] >= 0.95 and r["precision"] >= 0.95 and r["rel_err"] <= 0.10
    ]
    ok_star = [
        r
        for r in rows
        if r["recall"] >= 0.95 and r["precision_star"] >= 0.95 and r["rel_err_star"] <= 0.10
    ]
    print(f"\n{len(ok)}/{len(rows)} rows meet recall & precision >= 0.95 and error <= 10 %")
    print(f"{len(ok_star)}/{len(rows)} with prec* and err* (clean clip's own artifacts set aside)")
    print("\nper artifact (frames pooled over clips):")
    for kind in dict.fromkeys(r["artifact"] for r in rows):
        rs = [r for r in rows if r["artifact"] == kind]
        tp = sum(r["recall"] * r["P"] for r in rs if np.isfinite(r["recall"]))
        P = sum(r["P"] for r in rs)
        errs = [r["rel_err_star"] for r in rs if np.isfinite(r["rel_err_star"])]
        print(
            f"  {kind:13s} clips {len(rs)}  recall {tp / max(P, 1):.3f}  "
            f"precision min {min(r['precision'] for r in rs):.2f} "
            f"(prec* min {min(r['precision_star'] for r in rs):.2f})  "
            f"err* median {100 * float(np.median(errs)) if errs else float('nan'):.1f} %  "
            f"clean flagged max {max(r['clean_pct'] for r in rs):.1f} %"
        )
    print(
        "\nclean clips (the ground truth itself; % = share of frames flagged, mm; "
        "jitter also in % of scale):"
    )
    hdr2 = f"{'clip':22s} " + " ".join(f"{h:>8s}" for h, _, _ in CLEAN_COLUMNS) + " jit%scl"
    print(hdr2 + "\n" + "-" * len(hdr2))
    for name, rep in cleans:
        print(_clean_line(name, rep))
    print("\nnotes:")
    for n in notes:
        print("  " + n)
    return 0


if __name__ == "__main__":
    sys.exit(main())
