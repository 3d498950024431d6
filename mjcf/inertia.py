"""Mass properties of the builder's geometry: capsules, spheres and convex meshes.

MuJoCo computes each body's inertia from its geoms itself; these closed forms let the
builder know masses before compiling (to honour ``total_mass``, to report, to size
actuators) and let the tests check MuJoCo's numbers against an independent source.
Geoms of neighbouring bones overlap (two capsules share the ball around their
joint), so summing their volumes would count that space twice: a fox of fat capsules
would weigh three times its mesh. :func:`union_shares` splits the union of all geoms
among them instead (each point of space counts once, shared equally by the geoms that
contain it), and the builder gives each geom the density that makes its mass
``density × its share``: the character weighs ``density × the volume it occupies``.

A massless body (no geometry: the armature root of a glTF rig, a joint coincident with
its child) gets :func:`placeholder_inertia` so MuJoCo accepts it as a moving body.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import trimesh
from numpy.typing import NDArray

__all__ = [
    "PLACEHOLDER_RADIUS",
    "Solid",
    "capsule_inertia",
    "capsule_volume",
    "mesh_volume",
    "placeholder_inertia",
    "sphere_inertia",
    "sphere_volume",
    "union_shares",
]

#: Radius of the placeholder sphere whose mass a geometry-less body gets, relative to
#: the character's scale (1 % of it: a fox's armature root weighs a few grams).
PLACEHOLDER_RADIUS = 0.01


def capsule_volume(radius: float, length: float) -> float:
    """m³ of a capsule: a cylinder of ``length`` (between the cap centres) and two
    hemispherical caps of ``radius``."""
    r, L = float(radius), float(length)
    return math.pi * r * r * L + 4.0 / 3.0 * math.pi * r**3


def sphere_volume(radius: float) -> float:
    return 4.0 / 3.0 * math.pi * float(radius) ** 3


def capsule_inertia(radius: float, length: float, density: float) -> tuple[float, NDArray]:
    """Mass (kg) and principal moments (3,) kg·m² about the centre of mass, the axis
    along z (``[I_xx, I_yy, I_zz]``, ``I_xx = I_yy``).

    Cylinder plus two hemispheres, each hemisphere's centre of mass ``3r/8`` beyond the
    cylinder's end (parallel-axis theorem): the closed form MuJoCo also uses.
    """
    r, L, rho = float(radius), float(length), float(density)
    m_cyl = rho * math.pi * r * r * L
    m_sph = rho * 4.0 / 3.0 * math.pi * r**3
    i_axis = m_cyl * r * r / 2.0 + m_sph * 2.0 * r * r / 5.0
    i_perp = m_cyl * (L * L / 12.0 + r * r / 4.0) + m_sph * (
        2.0 * r * r / 5.0 + L * L / 4.0 + 3.0 * L * r / 8.0
    )
    return m_cyl + m_sph, np.array([i_perp, i_perp, i_axis])


def sphere_inertia(radius: float, density: float) -> tuple[float, NDArray]:
    """Mass (kg) and principal moments (3,) kg·m² of a solid sphere."""
    m = float(density) * sphere_volume(radius)
    i = 2.0 / 5.0 * m * float(radius) ** 2
    return m, np.array([i, i, i])


def mesh_volume(mesh: trimesh.Trimesh) -> float:
    """m³ enclosed by a closed mesh (absolute value, so face winding does not matter)."""
    return float(abs(mesh.volume))


def placeholder_inertia(scale: float, density: float) -> tuple[float, NDArray]:
    """Mass and moments of a geometry-less body: a sphere of radius
    ``PLACEHOLDER_RADIUS × scale`` at the body's origin."""
    return sphere_inertia(PLACEHOLDER_RADIUS * scale, density)


@dataclass(frozen=True, eq=False)
class Solid:
    """A geom in a common frame for :func:`union_shares`: a capsule (``a``, ``b``,
    ``radius``; ``a == b`` for a sphere) or a convex hull (``hull`` vertices (N, 3))."""

    a: NDArray[np.float64]
    b: NDArray[np.float64]
    radius: float = 0.0
    hull: NDArray[np.float64] | None = None

    @cached_property
    def _equations(self) -> NDArray[np.float64]:
        from scipy.spatial import ConvexHull

        assert self.hull is not None
        return ConvexHull(self.hull).equations

    @cached_property
    def bounds(self) -> NDArray[np.float64]:
        """(2, 3) axis-aligned bounding box."""
        if self.hull is not None:
            return np.stack((self.hull.min(axis=0), self.hull.max(axis=0)))
        lo = np.minimum(self.a, self.b) - self.radius
        hi = np.maximum(self.a, self.b) + self.radius
        return np.stack((lo, hi))

    @cached_property
    def volume(self) -> float:
        if self.hull is not None:
            from scipy.spatial import ConvexHull

            return float(ConvexHull(self.hull).volume)
        return capsule_volume(self.radius, float(np.linalg.norm(self.b - self.a)))

    def contains(self, x: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(N,) whether points (N, 3) lie inside."""
        if self.hull is not None:
            eq = self._equations
            return np.all(x @ eq[:, :3].T + eq[:, 3] <= 1e-12, axis=1)
        ab = self.b - self.a
        L2 = float(ab @ ab)
        if L2 <= 0:
            d = np.linalg.norm(x - self.a, axis=1)
        else:
            t = np.clip((x - self.a) @ ab / L2, 0.0, 1.0)
            d = np.linalg.norm(x - (self.a + t[:, None] * ab), axis=1)
        return d <= self.radius

    def sample(self, n: int, rng: np.random.Generator) -> NDArray[np.float64]:
        """``n`` points uniformly inside (rejection from a tight box)."""
        out: list[NDArray[np.float64]] = []
        got = 0
        if self.hull is None:
            # Sample in the capsule's own frame (acceptance > 1/2), then rotate.
            ab = self.b - self.a
            L = float(np.linalg.norm(ab))
            z = ab / L if L > 0 else np.array([0.0, 0.0, 1.0])
            x = np.cross(z, [1.0, 0.0, 0.0])
            if np.linalg.norm(x) < 1e-6:
                x = np.cross(z, [0.0, 1.0, 0.0])
            x /= np.linalg.norm(x)
            y = np.cross(z, x)
            r = self.radius
            lo, hi = np.array([-r, -r, -r]), np.array([r, r, L + r])
            frame = np.stack((x, y, z))
            for _ in range(100):
                u = lo + (hi - lo) * rng.random((2 * n, 3))
                w = self.a + u @ frame
                w = w[self.contains(w)]
                out.append(w)
                got += len(w)
                if got >= n:
                    break
        else:
            lo, hi = self.bounds
            for _ in range(200):
                w = lo + (hi - lo) * rng.random((4 * n, 3))
                w = w[self.contains(w)]
                out.append(w)
                got += len(w)
                if got >= n:
                    break
        pts = np.concatenate(out) if out else np.zeros((0, 3))
        return pts[:n]


def _capsules_count(x: NDArray[np.float64], a: NDArray, b: NDArray, r: NDArray) -> NDArray:
    """(N,) how many capsules ``(a, b, r)`` (H, 3), (H, 3), (H,) contain each point."""
    ab = b - a  # (H, 3)
    L2 = np.einsum("hi,hi->h", ab, ab)
    rel = x[:, None, :] - a[None]  # (N, H, 3)
    t = np.einsum("nhi,hi->nh", rel, ab) / np.where(L2 > 0, L2, 1.0)
    t = np.clip(np.where(L2 > 0, t, 0.0), 0.0, 1.0)
    d = rel - t[..., None] * ab[None]
    return np.sum(np.einsum("nhi,nhi->nh", d, d) <= (r * r)[None], axis=1)


def union_shares(
    solids: Sequence[Solid], samples: int = 1024, seed: int = 0
) -> NDArray[np.float64]:
    """(G,) each solid's share of the volume of their union, m³ (sums to the union's
    volume): ``share_g = ∫_g 1/k(x) dx`` with ``k(x)`` the number of solids containing
    ``x``, estimated with ``samples`` uniform points per solid (deterministic for a
    given ``seed``; relative error about ``1/sqrt(samples)`` of the overlapping part)."""
    rng = np.random.default_rng(seed)
    G = len(solids)
    out = np.zeros(G)
    if G == 0:
        return out
    bounds = np.stack([s.bounds for s in solids])  # (G, 2, 3)
    overlap = np.all(bounds[None, :, 0] <= bounds[:, None, 1], axis=2) & np.all(
        bounds[None, :, 1] >= bounds[:, None, 0], axis=2
    )
    np.fill_diagonal(overlap, False)
    is_hull = np.array([s.hull is not None for s in solids])
    A = np.stack([s.a for s in solids])
    B = np.stack([s.b for s in solids])
    Rr = np.array([s.radius for s in solids])
    for g, sol in enumerate(solids):
        vol = sol.volume
        near = np.flatnonzero(overlap[g])
        if len(near) == 0:
            out[g] = vol
            continue
        pts = sol.sample(samples, rng)
        if len(pts) == 0:
            out[g] = vol
            continue
        k = np.ones(len(pts))
        caps = near[~is_hull[near]]
        if len(caps):
            k += _capsules_count(pts, A[caps], B[caps], Rr[caps])
        for h in near[is_hull[near]]:
            k += solids[h].contains(pts)
        out[g] = vol * float(np.mean(1.0 / k))
    return out
