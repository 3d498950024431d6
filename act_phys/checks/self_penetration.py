"""Family 3 — self-penetration.

MuJoCo's own collision detection (``mj_collision``, run in the context's single
kinematic pass) between every body pair the model does not exclude: contype/conaffinity,
the parent-child filter and ``<exclude>`` elements are MuJoCo's, so a model built by
``mjcf.build`` (which also excludes pairs that overlap at rest) is scored on exactly
the pairs it declares collidable. Contacts with geoms welded to the world (the floor)
are left out: they are the ground family's business. Penetration depth is MuJoCo's
``-dist`` (exact for sphere/capsule/box primitives; the convex-hull approximation for
meshes).

Per frame the deepest penetration over all pairs and the body pair it belongs to; the
share of frames deeper than the tolerance (1 mm by default); the worst pairs by their
maximum depth.
"""

from __future__ import annotations

import numpy as np

from act_phys.checks.base import CheckContext, CheckOptions, FamilyResult

__all__ = ["run"]


def run(ctx: CheckContext, *, options: CheckOptions | None = None) -> FamilyResult:
    """Self-penetration from the context's contacts (see the module docstring).

    Series
    ------
    depth : (T,) deepest body-body penetration, m (0 without any)
    pair : (T,) int, index into ``details["pairs"]`` of the deepest pair (-1 without)
    pairs_over_tolerance : (T,) int, how many body pairs penetrate deeper than the tolerance
    """
    opt = options or CheckOptions()
    m = ctx.model
    T = ctx.num_frames
    tol = float(opt.self_penetration_tolerance)
    c = ctx.contacts
    depth = np.zeros(T)
    pair_idx = np.full(T, -1, dtype=np.int64)
    n_over = np.zeros(T, dtype=np.int64)
    pair_names: list[list[str]] = []
    worst: list[dict[str, object]] = []
    if len(c):
        bodies = np.sort(c.body, axis=1)
        keys, inv = np.unique(bodies, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        d = -c.dist
        # Deepest per (frame, pair), then per frame.
        fp = c.frame * len(keys) + inv
        ufp, fp_inv = np.unique(fp, return_inverse=True)
        fp_depth = np.zeros(len(ufp))
        np.maximum.at(fp_depth, fp_inv.reshape(-1), d)
        fr = ufp // len(keys)
        pr = ufp % len(keys)
        np.add.at(n_over, fr[fp_depth > tol], 1)
        order = np.lexsort((-fp_depth, fr))  # by frame, deepest first
        first = np.ones(len(order), bool)
        first[1:] = fr[order][1:] != fr[order][:-1]
        sel = order[first]
        depth[fr[sel]] = fp_depth[sel]
        pair_idx[fr[sel]] = pr[sel]
        pair_names = [[m.body(int(a)).name, m.body(int(b)).name] for a, b in keys]
        pair_max = np.zeros(len(keys))
        np.maximum.at(pair_max, pr, fp_depth)
        pair_frames = np.bincount(pr[fp_depth > tol], minlength=len(keys))
        for k in np.argsort(-pair_max)[: opt.worst]:
            worst.append(
                {
                    "bodies": pair_names[k],
                    "max_mm": float(pair_max[k] * 1000.0),
                    "frames_pct": float(100.0 * pair_frames[k] / T),
                }
            )
    over = depth > tol
    return FamilyResult(
        name="self_penetration",
        series={"depth": depth, "pair": pair_idx, "pairs_over_tolerance": n_over},
        summary={
            "self_penetration_max_mm": float(depth.max() * 1000.0),
            "self_penetration_mean_mm": float(depth.mean() * 1000.0),
            "self_penetration_frames_pct": float(100.0 * over.mean()),
        },
        thresholds={"self_penetration_tolerance_m": tol},
        details={"pairs": pair_names, "worst_pairs": worst},
    )
