"""retarget.refine against ground truth: artifacts removed, tracks kept, speed.

Run: ``python benchmarks/bench_refine.py [--clips fox,cmu] [--artifacts skate,limit]
[--frames 90] [--no-speed] [--no-quality] [--regenerate-gt] [--least-squares] [--no-tracks]``.

Ground truth
    The CMU human (examples/data/cmu_01_01.bvh, 120 fps resampled to 30 fps, the first
    200 frames) is real motion capture. The bundled glTF clips are in-place game loops:
    their planted feet slide backwards by design, their capsule bodies (fitted by
    mjcf.build) overlap at some joints all through the clip, and their floor is not at
    z = 0. So each asset clip is prepared first: looped to ``--frames`` frames, its floor
    moved to z = 0, treadmill-compensated (the root moves at the planted feet's mean
    backward speed), the body pairs that already interpenetrate in it excluded from
    collision (they are capsule-fitting overlaps, not artifacts), and then made
    physically valid by refine itself against its own noise-free tracks (planted feet,
    nothing below the floor; the feet are planted even where the raw clip's tracks
    slide, ``slide_from_tracks=False``, except on the snake, which slides on its
    belly). That cleaned clip is the ground truth; how far it is from the raw clip is
    printed (``prep``). The cleaned clips are stored in ``benchmarks/data`` with the
    revision that made them and used while the raw clip they came from is the same, so
    that the ground truth does not move whenever refine's defaults change;
    ``--regenerate-gt`` cleans and stores them anew.

Tracks
    Asset clips: synthetic tracks of the skinned mesh (act_phys.synthetic_tracks: 256
    surface points, 5 mm noise, occlusion from the front camera, 10 distractors). CMU
    (no mesh): 128 points rigidly attached to random bones (a one-joint skin prior with
    exact anchors), 5 mm noise, 10 % dropout, 10 distractors.

Artifacts (act_phys.corrupt.inject, middle half of the clip unless the artifact chooses):
    skate 0.05 s, penetrate 0.03 s, float 0.05 s, limit 0.3 rad, selfpen 0.02 s (the
    middle quarter when the injector cannot hold it over the middle half),
    jitter 0.05 rad (s: the character's scale); "clean" refines the ground truth itself
    (with its noisy tracks): the noise floor of the method. The ``gt exact-tr`` row
    refines the ground truth with the same tracks without their noise: what the
    smoothness and the contacts alone change (the MPJPE floor without track noise).

For every clip and artifact the table gives, for the corrupted input, the refined
motion and the per-frame IK baseline (retarget.ik.solve_ik to the surface tracks, each
on its dominant joint's anchor, warm-started from the corrupted motion): foot skating
(mm/frame, all in-contact frames; ``skate_art`` on the artifact's frames and, where it
names contact bodies, on those: the dragged foot), max penetration (mm), floating
(mm), max self-penetration (mm), max joint-limit excess (deg), track error (mm,
surface tracks), MPJPE to ground truth (mm, body origins), jerk
(rad/s³). Skating's goal is on the artifact's frames, relative to the ground truth's
own skating there. Goals (issue 5): skating −90 %, penetration −95 %, joint-limit excess 0
(1e-6 rad), self-penetration −90 %, track error ≤ 1.1 × ground truth's own, MPJPE below
the corrupted input's.

Speed: the fox Walk looped to 200 and 1000 frames, corrupted by penetration, refined
with its tracks (windows of 64, overlap 16): setup time, solve time, frames/s; the last
row is the other closeness (``RefineOptions.least_squares``, or the default under
``--least-squares``) at 1000 frames, for the ratio of the two within one run.

``--least-squares``: every refine (the rows, the exact-track floor, the speed rows) with
``RefineOptions.least_squares`` instead of the defaults.

``--no-tracks``: the same refines without the tracks (a generated clip has none); the
``exact-tr`` row is then the ground truth refined without tracks, and the track
error column still measures against the noisy tracks, so its goal is not the
issue's.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "examples" / "data"
ASSETS = {"fox": "Walk", "horse": "Walk", "spider": "Walk", "bird": "Walk", "snake": "Side winding"}
MAGNITUDE = {  # relative to scale (m) unless rad
    "skate": ("rel", 0.05),
    "penetrate": ("rel", 0.03),
    "float": ("rel", 0.05),
    "limit": ("rad", 0.3),
    "selfpen": ("rel", 0.02),
    "jitter": ("rad", 0.05),
}


#: Where the cleaned ground truths are stored (``--regenerate-gt`` rewrites them).
GT_DIR = Path(__file__).resolve().parent / "data"
#: Set by ``--regenerate-gt``: clean every clip anew and store the result.
REGENERATE_GT = False
#: Set by ``--least-squares``: refine with RefineOptions.least_squares instead of the defaults.
LEAST_SQUARES = False
#: Set by ``--no-tracks``: refine every row and the speed case without their tracks (a
#: generated clip that has none); the ground truths are still cleaned with theirs.
NO_TRACKS = False


def observed(tracks, skin):
    """The (tracks, skin) refine gets in this run: none under ``--no-tracks``."""
    return (None, None) if NO_TRACKS else (tracks, skin)


def options(**kw):
    """The refine options of this run (``kw`` on top)."""
    from retarget.refine import RefineOptions

    return RefineOptions.least_squares(**kw) if LEAST_SQUARES else RefineOptions(**kw)


def _gt_path(name, frames):
    return GT_DIR / f"gt_{name}_{frames if name != 'cmu' else 'bvh'}.npz"


def _raw_key(q_raw):
    import hashlib

    # Rounded: the same raw clip on another machine may differ in the last bits.
    return hashlib.sha256(np.round(np.asarray(q_raw, np.float64), 6).tobytes()).hexdigest()


def _load_gt(name, frames, q_raw):
    """(qpos, prep m, source) of the stored ground truth of this raw clip, or None."""
    path = _gt_path(name, frames)
    if not path.exists():
        return None
    with np.load(path) as z:
        if str(z["raw_key"]) != _raw_key(q_raw) or z["qpos"].shape != np.shape(q_raw):
            return None
        return z["qpos"].astype(np.float64), float(z["prep"]), f"stored ({z['made_by']})"


def _save_gt(name, frames, q_raw, qpos, prep):
    import os
    import subprocess

    try:
        rev = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip()
    except OSError:
        rev = ""
    GT_DIR.mkdir(exist_ok=True)
    path = _gt_path(name, frames)
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(
        tmp,
        qpos=np.asarray(qpos, np.float64),
        prep=prep,
        raw_key=_raw_key(q_raw),
        made_by=f"refine at {rev or 'an unknown revision'}",
    )
    os.replace(tmp, path)


# =========================================================================== preparation


def treadmill(model, q_cycle, fps, T):
    """Loop a cycle to ``T`` frames with its floor at z = 0 and the root moving at the
    planted feet's mean backward speed."""
    from act_phys.checks import check
    from act_phys.checks.base import CheckContext
    from act_phys.checks.contact import lowest_geometry, resolve_contact_bodies, slide_velocity
    from retarget.optimize import Tangent

    tan = Tangent(model)
    q = np.array(q_cycle)
    step = np.linalg.norm(tan.difference(q[:-1], q[1:]), axis=1)
    if np.linalg.norm(tan.difference(q[-1:], q[:1])) < 0.2 * np.median(step):
        q = q[:-1]  # the loop repeats its first frame
    rep = check(model, q, fps, floor="auto")
    q[:, 2] -= rep.floor["height_m"]
    ctx = CheckContext(model, q, fps)
    bodies, _ = resolve_contact_bodies(model, None)
    low = lowest_geometry(ctx, bodies)
    # The planted foot of each frame is the lowest one; its slide is the treadmill.
    v = slide_velocity(ctx, low)
    lowest = np.argmin(low.height, axis=1)
    vm = v[np.arange(len(q)), lowest]
    vs = np.mean([np.roll(vm, s, axis=0) for s in range(-2, 3)], axis=0)
    n = len(q)
    reps = int(np.ceil(T / n))
    Q = np.tile(q, (reps, 1))[:T].copy()
    V = np.tile(vs, (reps, 1))[:T]
    Q[:, 0:2] -= np.concatenate([np.zeros((1, 2)), np.cumsum(V[:-1] / fps, axis=0)])
    return Q


def exclude_overlaps(built, qpos, tol):
    """Rebuild the model with every body pair penetrating deeper than ``tol`` in ``qpos``
    excluded from collision."""
    from act_phys.checks.base import CheckContext

    ctx = CheckContext(built.model, qpos, 30.0)
    c = ctx.contacts
    pairs = {tuple(sorted(map(int, b))) for b, d in zip(c.body, c.dist, strict=True) if -d > tol}
    spec = built.spec.copy() if hasattr(built.spec, "copy") else built.spec
    for a, b in sorted(pairs):
        spec.add_exclude(bodyname1=built.model.body(a).name, bodyname2=built.model.body(b).name)
    return spec.compile(), len(pairs)


def cmu_tracks(motion, joint_map, model, rng, n=128, noise=0.005, distractors=10):
    """Rigid-point tracks on a skeleton without a mesh and their exact one-joint prior."""
    from act_phys.tracks import SkinPrior, Tracks

    sk = motion.skeleton
    J = sk.num_joints
    kids = [list(np.flatnonzero(sk.parents == j)) for j in range(J)]
    movers = [j for j in range(J) if kids[j]]
    joints = rng.choice(movers, n)
    anchors = np.zeros((n, 1, 3))
    for k, j in enumerate(joints):
        off = sk.offsets[kids[j][0]]
        anchors[k, 0] = rng.uniform(0.1, 0.9) * off + rng.normal(0, 0.02, 3)
    prior = SkinPrior(joints[:, None], np.ones((n, 1)), J, anchors)
    x = prior.predict(motion)
    T = motion.num_frames
    x = x + rng.normal(0, noise, x.shape)
    vis = np.ones((T, n))
    for k in rng.choice(n, n // 10, replace=False):  # dropout runs
        a = rng.integers(0, T - 10)
        vis[a : a + rng.integers(5, 30), k] = 0.0
    lo, hi = x.reshape(-1, 3).min(0), x.reshape(-1, 3).max(0)
    walk = lo + rng.random((distractors, 3)) * (hi - lo)
    walk = walk + np.cumsum(
        rng.normal(0, 0.01 * np.linalg.norm(hi - lo), (T, distractors, 3)), axis=0
    )
    R0, p0 = motion.slice(0, 1).fk()
    da = np.einsum("ba,kb->ka", R0[0, 0], walk[0] - p0[0, 0])
    dj = np.zeros((distractors, 1), np.int64)
    prior = SkinPrior(
        np.concatenate((prior.joints, dj)),
        np.ones((n + distractors, 1)),
        J,
        np.concatenate((anchors, da[:, None])),
    )
    tr = Tracks(
        np.concatenate((x, walk), axis=1),
        np.concatenate((vis, np.ones((T, distractors))), axis=1),
        fps=motion.fps,
    )
    return tr, prior


class Clip:
    """A prepared ground-truth clip: model, joint map, qpos, tracks, skin prior."""

    def __init__(self, name, frames, rng):
        import mjcf
        from act_phys.io import load, load_asset
        from mjcf.options import BuildOptions

        self.name = name
        t0 = time.perf_counter()
        if name == "cmu":
            full = load(DATA / "cmu_01_01.bvh").resample(30.0)
            motion = full.slice(0, min(200, full.num_frames))
            built = mjcf.build(full.skeleton, None, (full,), BuildOptions())
            self.fps = motion.fps
            q_raw = built.joint_map.to_qpos(motion)
            from act_phys.checks import check

            q_raw[:, 2] -= check(built.model, q_raw, self.fps, floor="auto").floor["height_m"]
            self.asset = None
        else:
            asset = load_asset(DATA / f"{name}-animations.glb")
            clip = ASSETS[name]
            built = mjcf.build(asset.skeleton, asset, tuple(asset.clips.values()))
            m = asset.clip(clip)
            self.fps = m.fps
            q_raw = treadmill(built.model, built.joint_map.to_qpos(m), m.fps, frames)
            self.asset = asset
        self.built = built
        self.jm = built.joint_map
        scale_tol = 0.002
        self.model, self.excluded = exclude_overlaps(built, q_raw, scale_tol)
        from act_phys.checks.base import model_scale

        self.scale = model_scale(self.model)
        motion = self.jm.to_motion(q_raw, self.fps)
        # Noise-free tracks to clean the raw clip with (made even when the stored ground
        # truth is used: the CMU tracks draw from ``rng``, which the noisy ones continue).
        if self.asset is not None:
            from act_phys.synthetic_tracks import synthesize_tracks

            clean = synthesize_tracks(
                self.asset, motion, n=256, noise_mm=0.0, seed=1, occlusion=False
            )
            ctracks, cskin = clean.tracks, clean.skin_prior
        else:
            ctracks, cskin = cmu_tracks(motion, self.jm, self.model, rng, noise=0.0, distractors=0)
        # The ground truth: stored (benchmarks/data) when it was cleaned from this very
        # raw clip, so that it does not move with refine's own defaults; else cleaned.
        cached = _load_gt(name, frames, q_raw)
        if cached is not None and not REGENERATE_GT:
            self.qpos, self.prep, self.gt_source = cached
        else:
            self.qpos, self.prep = self._clean(name, q_raw, ctracks, cskin)
            self.gt_source = "cleaned now"
            if REGENERATE_GT:
                _save_gt(name, frames, q_raw, self.qpos, self.prep)
                self.gt_source = "cleaned now, stored"
            elif cached is None and _gt_path(name, frames).exists():
                self.gt_source = "cleaned now: the stored one is of another raw clip"
        motion = self.jm.to_motion(self.qpos, self.fps)
        self._motion = motion
        if self.asset is not None:
            syn = synthesize_tracks(
                self.asset, motion, n=256, noise_mm=5.0, distractors=10, seed=2, occlusion_stride=2
            )
            self.tracks, self.skin, self.distractor = syn.tracks, syn.skin_prior, syn.is_distractor
        else:
            self._rng_state = rng.bit_generator.state
            self.tracks, self.skin = cmu_tracks(motion, self.jm, self.model, rng)
            self.distractor = np.arange(self.tracks.num_tracks) >= self.tracks.num_tracks - 10
        # Track error is measured on the surface tracks only (distractors follow nothing).
        self.eval_tracks = self.tracks.replace(valid=self.tracks.valid & ~self.distractor)
        self.setup = time.perf_counter() - t0

    def _clean(self, name, q_raw, tracks, skin):
        """(cleaned qpos, mean joint move m): refine against the clip's own noise-free
        ``tracks``."""
        from retarget.refine import RefineOptions, refine

        res = refine(
            self.model,
            q_raw,
            self.fps,
            tracks=tracks,
            skin=skin,
            joint_map=self.jm,
            # Feet planted whatever the raw clip's tracks say (an in-place loop slides
            # them by construction); the snake has no feet and slides on its belly.
            # Noise-free tracks without distractors need no outlier weights (which
            # would also make the ground truth move with refine's outlier scheme).
            # The least-squares closeness: the stored ground truths were cleaned with
            # it when it was the default, and --regenerate-gt should make the same.
            options=RefineOptions.least_squares(
                reports=False,
                self_collision=False,
                slide_from_tracks=name == "snake",
                track_outlier=None,
            ),
        )
        prep = float(np.mean(np.linalg.norm(self._pos(res.qpos) - self._pos(q_raw), axis=-1)))
        return res.qpos, prep

    def exact_tracks(self):
        """The same tracks (points, occlusion, dropout, distractors) without their noise."""
        if self.asset is not None:
            from act_phys.synthetic_tracks import synthesize_tracks

            return synthesize_tracks(
                self.asset,
                self._motion,
                n=256,
                noise_mm=0.0,
                distractors=10,
                seed=2,
                occlusion_stride=2,
            ).tracks
        rng = np.random.default_rng()
        rng.bit_generator.state = self._rng_state
        return cmu_tracks(self._motion, self.jm, self.model, rng, noise=0.0)[0]

    def _pos(self, q):
        from retarget.optimize import Sweep

        ids = self.jm.body_ids(self.model)
        return Sweep(self.model, threads=1)(q, jac=False).xpos[:, ids]

    def metrics(self, q, frames=None, bodies=None):
        from act_phys.checks import check

        r = check(
            self.model, q, self.fps, tracks=self.eval_tracks, skin=self.skin, joint_map=self.jm
        )
        s = r.summary
        c = r.families["contact"]
        ic = c.series["in_contact"]
        slide = c.series["slide_speed"] / self.fps * 1000.0
        sel = ic & (frames[:, None] if frames is not None and frames.any() else True)
        # The artifact's own bodies (the dragged foot), where it names any among the
        # contact bodies: the other feet's skating would dilute the measure.
        names = list(c.details.get("bodies") or [])
        cols = [names.index(b) for b in (bodies or ()) if b in names]
        if cols:
            keep = np.zeros(ic.shape[1], bool)
            keep[cols] = True
            sel = sel & keep[None, :]
        return {
            "skate_art": float(slide[sel].mean()) if sel.any() else 0.0,
            "skate": s.get("foot_skating_mm") or 0.0,
            "pen": s.get("penetration_max_mm") or 0.0,
            "float": s.get("floating_mm") or 0.0,
            "selfpen": s.get("self_penetration_max_mm") or 0.0,
            "limit": s.get("joint_limit_max_deg") or 0.0,
            "track": s.get("track_error_mm") or 0.0,
            "mpjpe": float(np.mean(np.linalg.norm(self._pos(q) - self._pos(self.qpos), axis=-1)))
            * 1000,
            "jerk": s.get("jerk") or 0.0,
        }


def ik_baseline(clip, q_init):
    """Per-frame IK to the surface tracks (each on its dominant joint's anchor). It has
    no outlier rejection, so it is spared the distractors (ground-truth knowledge)."""
    from retarget.ik import solve_ik
    from retarget.kinematics import PointSet

    skin, tr = clip.skin, clip.tracks
    s = np.argmax(skin.weights, axis=1)
    j = skin.joints[np.arange(skin.num_tracks), s]
    body = clip.jm.body_ids(clip.model)[j]
    pts = PointSet(body, skin.anchors[np.arange(skin.num_tracks), s])
    seen = tr.observed() & ~clip.distractor[None, :]
    tgt = np.where(seen[..., None], tr.positions, np.nan)
    res = solve_ik(clip.model, tgt, pts, qpos_init=q_init, posture_weight=1e-4, iters=20)
    return res.qpos, res.seconds


def corrupt(clip, artifact, seed=0):
    """(corrupted qpos, (T,) frames the artifact affects) of one artifact on the clip."""
    from act_phys.corrupt import inject

    if artifact == "clean":
        return clip.qpos.copy(), np.zeros(len(clip.qpos), bool), ()
    from act_phys.errors import SolverError

    kind, v = MAGNITUDE[artifact]
    mag = v * clip.scale if kind == "rel" else v
    T = len(clip.qpos)
    # The default range (the middle half) first; a self-penetration the injector cannot
    # hold that long (the limb would sweep through other bodies) gets the middle quarter.
    ranges = [None, (3 * T // 8, 5 * T // 8)] if artifact == "selfpen" else [None]
    for k, frames in enumerate(ranges):
        try:
            inj = inject(
                clip.model,
                clip.qpos,
                clip.fps,
                artifact,
                magnitude=mag,
                seed=seed,
                joint_map=clip.jm,
                frames=frames,
            )
            break
        except SolverError:
            if k == len(ranges) - 1:
                raise
    mask = np.asarray(inj.labels.mask, bool).reshape(T, -1).any(axis=1)
    return inj.qpos, mask, tuple(inj.labels.bodies or ())


COLS = ("skate", "skate_art", "pen", "float", "selfpen", "limit", "track", "mpjpe", "jerk")


def fmt(d):
    return " ".join(f"{d[c]:8.2f}" for c in COLS)


def quality(clips, artifacts, frames):
    from retarget.refine import refine

    rng = np.random.default_rng(0)
    header = "clip     artifact   motion   " + " ".join(f"{c:>8s}" for c in COLS) + "   time s"
    print(header)
    print("-" * len(header))
    goals = []
    for name in clips:
        clip = Clip(name, frames, rng)
        gt = clip.metrics(clip.qpos)
        gt_frames = {}
        print(
            f"{name:8s} {'-':10s} {'gt':8s} {fmt(gt)}   prep {clip.setup:.0f} s, "
            f"cleaning moved joints {clip.prep * 1000:.1f} mm, excluded pairs {clip.excluded}, "
            f"ground truth {clip.gt_source}"
        )
        # The floor of the MPJPE column: the ground truth refined with its tracks
        # without their noise (what the smoothness and the contacts alone change).
        tr, sk = observed(clip.exact_tracks(), clip.skin)
        exact = refine(
            clip.model,
            clip.qpos,
            clip.fps,
            tracks=tr,
            skin=sk,
            joint_map=clip.jm,
            options=options(reports=False),
        )
        print(f"{name:8s} {'gt':10s} {'exact-tr':8s} {fmt(clip.metrics(exact.qpos))}")
        for art in artifacts:
            try:
                qc, mask, bodies = corrupt(clip, art)
            except Exception as exc:  # an artifact a clip cannot take (no limited joint...)
                print(f"{name:8s} {art:10s} skipped: {exc}")
                continue
            gt_frames[art] = clip.metrics(clip.qpos, mask, bodies)
            t0 = time.perf_counter()
            tr, sk = observed(clip.tracks, clip.skin)
            res = refine(
                clip.model,
                qc,
                clip.fps,
                tracks=tr,
                skin=sk,
                joint_map=clip.jm,
                options=options(reports=False),
            )
            t_ref = time.perf_counter() - t0
            q_ik, t_ik = ik_baseline(clip, qc)
            b, a, k = (clip.metrics(x, mask, bodies) for x in (qc, res.qpos, q_ik))
            print(f"{name:8s} {art:10s} {'input':8s} {fmt(b)}")
            print(f"{'':8s} {'':10s} {'refined':8s} {fmt(a)}   {t_ref:6.1f}")
            print(f"{'':8s} {'':10s} {'ik':8s} {fmt(k)}   {t_ik:6.1f}")
            goals.append((name, art, gt_frames[art], b, a))
        sys.stdout.flush()
    print()
    print("goals (issue 5), per clip and artifact where the artifact is present:")
    for name, art, gt, b, a in goals:
        checks = []
        if art == "skate":
            # Skating the artifact added, on its frames: the clean clip's own is the floor.
            gain = b["skate_art"] - gt["skate_art"]
            checks.append(("skating -90%", a["skate_art"] - gt["skate_art"] <= 0.1 * gain))
        if art == "penetrate":
            checks.append(("penetration -95%", a["pen"] <= 0.05 * b["pen"]))
        if art == "selfpen":
            checks.append(("self-penetration -90%", a["selfpen"] <= 0.1 * b["selfpen"]))
        checks.append(("joint limits 0", a["limit"] <= np.degrees(1e-6)))
        checks.append(("track <= 1.1 gt", a["track"] <= 1.1 * gt["track"]))
        if art != "clean":
            checks.append(("mpjpe < input", a["mpjpe"] < b["mpjpe"]))
        print(
            f"  {name:8s} {art:10s} "
            + ", ".join(f"{n}: {'ok' if ok else 'MISSED'}" for n, ok in checks)
        )


def speed():
    from retarget.refine import RefineOptions, refine

    print("speed: fox Walk (49 joints), penetration artifact, 256 tracks, windows 64/16")
    rng = np.random.default_rng(0)
    base = Clip("fox", 1000, rng)
    print(f"ground truth {base.gt_source}")
    print(
        f"{'frames':>7s} {'chains':>7s} {'setup s':>8s} {'solve s':>8s} {'frames/s':>9s} "
        f"{'ms/frame':>9s} {'iters':>6s} {'factor.':>8s}"
    )
    per = {}
    parts = ("linearize", "assemble", "factor", "solve", "line_search", "sweep")
    split = {}
    # The last row: RefineOptions.least_squares (or the default under --least-squares) on the same
    # case, for the ratio of the two within one run.
    other = RefineOptions if LEAST_SQUARES else RefineOptions.least_squares
    for T, workers, make in (
        (200, None, options),
        (1000, None, options),
        (1000, 1, options),
        (1000, None, other),
    ):
        from act_phys.corrupt import inject
        from act_phys.tracks import Tracks

        q = base.qpos[:T]
        qc = inject(base.model, q, base.fps, "penetrate", magnitude=0.03 * base.scale).qpos
        tr = base.tracks
        tracks = Tracks(tr.positions[:T], tr.visibility[:T], tr.valid, tr.fps)
        t0 = time.perf_counter()
        tr, sk = observed(tracks, base.skin)
        res = refine(
            base.model,
            qc,
            base.fps,
            tracks=tr,
            skin=sk,
            joint_map=base.jm,
            options=make(reports=False, workers=workers),
        )
        total = time.perf_counter() - t0
        s = res.solver
        label = "" if make is options else ("  default" if LEAST_SQUARES else "  least-squares")
        if not label:
            if workers is None:
                per[T] = s["solve_s"] / T
            split[(T, int(s["chains"]))] = (s["solve_s"], {k: s[k] for k in parts})
        print(
            f"{T:7d} {int(s['chains']):7d} {s['setup_s']:8.2f} {s['solve_s']:8.2f} "
            f"{T / s['solve_s']:9.1f} {1000 * s['solve_s'] / T:9.2f} {s['iterations']:6d} "
            f"{int(s['factorizations']):8d}   (total {total:.1f} s){label}"
        )
    print(f"per-frame cost 1000 vs 200 frames: {per[1000] / per[200]:.2f}x")
    print("where the time goes at 1000 frames (s, summed over the chains' threads):")
    print(f"{'chains':>7s} {'wall':>7s} {'sum':>7s} " + " ".join(f"{k:>11s}" for k in parts))
    for (T, chains), (wall, d) in sorted(split.items()):
        if T == 1000:
            print(
                f"{chains:7d} {wall:7.2f} {sum(d.values()):7.2f} "
                + " ".join(f"{d[k]:11.2f}" for k in parts)
            )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", default="fox,horse,spider,bird,snake,cmu")
    ap.add_argument("--artifacts", default="clean,skate,penetrate,float,limit,selfpen,jitter")
    ap.add_argument("--frames", type=int, default=90, help="frames of each looped asset clip")
    ap.add_argument("--no-speed", action="store_true")
    ap.add_argument("--no-quality", action="store_true")
    ap.add_argument(
        "--least-squares",
        action="store_true",
        help="refine with RefineOptions.least_squares throughout",
    )
    ap.add_argument(
        "--no-tracks", action="store_true", help="refine the rows and the speed case without tracks"
    )
    ap.add_argument(
        "--regenerate-gt",
        action="store_true",
        help="clean the ground truths anew with the current refine and store them",
    )
    args = ap.parse_args(argv)
    global REGENERATE_GT, LEAST_SQUARES, NO_TRACKS
    LEAST_SQUARES = args.least_squares
    NO_TRACKS = args.no_tracks
    print(f"machine: {machine()}")
    print(f"mujoco {mujoco.__version__}, numpy {np.__version__}")
    if args.regenerate_gt:
        # Every named clip and the speed case's clip (the same rng sequence as the
        # quality table: the CMU tracks draw from it).
        REGENERATE_GT = True
        rng = np.random.default_rng(0)
        for name, frames in [(n, args.frames) for n in args.clips.split(",")] + [("fox", 1000)]:
            clip = Clip(name, frames, rng)
            print(f"ground truth {name} ({frames} frames): {clip.gt_source}", flush=True)
        REGENERATE_GT = False
        if args.no_quality and args.no_speed:
            return
    if not args.no_quality:
        quality(args.clips.split(","), args.artifacts.split(","), args.frames)
    if not args.no_speed:
        speed()


if __name__ == "__main__":
    main()
