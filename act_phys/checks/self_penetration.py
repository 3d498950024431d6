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
maximum depth. Per pair and frame the pair's own depth (``pair_depth``, one column for
each body pair that touches in some frame, named in ``details["pairs"]``), so an
overlap of one pair can be followed even in frames where another pair is deeper.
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
    pair_depth : (T, P) deepest penetration of each body pair of ``details["pairs"]``, m
        (0 where the pair does not touch)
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
    pair_depth = np.zeros((T, 0))
    worst: list[dict[str, object]] = []
    if len(c):
        nb = m.nbody
        lo_b = np.minimum(c.body[:, 0], c.body[:, 1])
        hi_b = np.maximum(c.body[:, 0], c.body[:, 1])
        keys, pr = np.unique(lo_b * nb + hi_b, return_inverse=True)  # body pairs
        pr = pr.reshape(-1)
        P = len(keys)
        d = -c.dist
        # per frame: the deepest contact and its pair (the first one at that depth)
        np.maximum.at(depth, c.frame, d)
        at_max = np.flatnonzero(d == depth[c.frame])
        first = np.unique(c.frame[at_max], return_index=True)[1]
        pair_idx[c.frame[at_max[first]]] = pr[at_max[first]]
        # body pairs deeper than the tolerance, counted once per frame
        over_fp = np.unique(c.frame[d > tol] * P + pr[d > tol])
        np.add.at(n_over, over_fp // P, 1)
        pair_names = [[m.body(int(k // nb)).name, m.body(int(k % nb)).name] for k in keys]
        pair_depth = np.zeros((T, P))
        np.maximum.at(pair_depth, (c.frame, pr), d)
        pair_max = pair_depth.max(axis=0)
        pair_frames = np.bincount(over_fp % P, minlength=P)
        for k in np.argsort(-pair_max, kind="stable")[: opt.worst]:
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
        series={
            "depth": depth,
            "pair": pair_idx,
            "pairs_over_tolerance": n_over,
            "pair_depth": pair_depth,
        },
        summary={
            "self_penetration_max_mm": float(depth.max() * 1000.0),
            "self_penetration_mean_mm": float(depth.mean() * 1000.0),
            "self_penetration_frames_pct": float(100.0 * over.mean()),
        },
        thresholds={"self_penetration_tolerance_m": tol},
        details={
            "pairs": pair_names,
            "worst_pairs": worst,
            "columns": {"pair_depth": ["/".join(p) for p in pair_names]},
        },
    )
