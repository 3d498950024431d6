"""Off-screen rendering of a qpos trajectory on its MuJoCo body: frames, videos, sheets.

A person judges a model by looking at it, so this module turns ``(model, qpos)`` into
images with a camera that follows the character, a visible floor and the contact
bodies coloured, and writes them as MP4, GIF, PNG or a PNG contact sheet.

OpenGL backend
--------------
MuJoCo 4.0.1 picks its OpenGL backend when ``mujoco`` is *imported*
(``mujoco/rendering/classic/gl_context.py`` reads ``MUJOCO_GL`` once, at import, and
``mujoco.Renderer`` uses that choice). Nearly every act-phys module imports mujoco, so
setting ``MUJOCO_GL`` here would come too late for ``mujoco.Renderer``. This module
therefore creates its own GL context (:func:`gl_backend`):

- ``MUJOCO_GL`` unset when mujoco was imported (mujoco chose its GLFW default, which
  needs a display): use ``mujoco.egl.GLContext`` directly, which works headless on a
  CPU-only machine with Mesa (llvmpipe), and set ``MUJOCO_GL=egl`` in this process
  (``setdefault``) so later imports agree;
- ``MUJOCO_GL`` set by the user (``egl``, ``osmesa``, ``glfw``...): use that choice and
  report it (``Renderer.backend``, printed by ``act-phys render``).

Rendering itself is MuJoCo's (``mjv_updateScene``, ``mjr_render``,
``mjr_readPixels``), the same calls ``mujoco.Renderer`` makes.

Looks
-----
Changes are made on a copy of the model, never on the caller's: geoms of the contact
bodies (those carrying a ``contact:<body>`` site, or a given list) are coloured
:data:`CONTACT_RGBA`, and so is the bone leading into a contact body whose own
geometry is tiny (a leg-tip sphere); plain grey body geoms get :data:`BODY_RGBA`; a floor plane
without a texture is tinted and gets a grid of lines drawn around the character, so
sliding feet and travel are visible; directional lights shine straight down from
above the character (shadows under the feet show contact); the shadow map is capped
at 2048² (the default 4096² costs ~3× the frame time in software GL).
"""

from __future__ import annotations

import copy
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from act_phys._atomic import atomic_path
from act_phys.errors import ActPhysError, InputError

__all__ = [
    "BODY_RGBA",
    "CONTACT_RGBA",
    "FLOOR_RGBA",
    "GRID_RGBA",
    "IMAGE_SUFFIXES",
    "SKY_HORIZON",
    "SKY_TOP",
    "VIDEO_SUFFIXES",
    "CameraPath",
    "Renderer",
    "camera_path",
    "check_output_path",
    "contact_body_ids",
    "contact_sheet",
    "gl_backend",
    "render_frames",
    "sheet_indices",
    "write_png",
    "write_video",
]

#: Colour of contact bodies (orange: far from the body and floor colours).
CONTACT_RGBA = (0.95, 0.42, 0.08, 1.0)
#: Colour given to body geoms that carry MuJoCo's default grey.
BODY_RGBA = (0.56, 0.64, 0.78, 1.0)
#: Tint of an untextured floor plane, and of its grid lines.
FLOOR_RGBA = (0.80, 0.80, 0.78, 1.0)
GRID_RGBA = (0.42, 0.44, 0.46, 1.0)
#: Sky gradient (top, horizon) painted where nothing was drawn: MuJoCo clears to black
#: and a skybox texture cannot be added to a compiled model.
SKY_TOP = (0.42, 0.56, 0.74)
SKY_HORIZON = (0.86, 0.90, 0.95)
VIDEO_SUFFIXES = (".mp4", ".gif")
IMAGE_SUFFIXES = (".png",)

_DEFAULT_GREY = np.array([0.5, 0.5, 0.5, 1.0])
_MAX_SHADOW = 2048
_CONTACT_PREFIX = "contact:"


# ---------------------------------------------------------------------- GL backend


def gl_backend() -> tuple[type, str]:
    """The GL context class to render with and the name of its backend.

    See the module docstring for the rule. Raises :class:`ActPhysError` when no
    backend can be loaded, with what to set.
    """
    from mujoco.rendering.classic import gl_context

    # The value mujoco saw at import time (the only one its Renderer honours).
    seen = getattr(gl_context, "_MUJOCO_GL", os.environ.get("MUJOCO_GL", "")).lower().strip()
    if seen in ("", "enable", "enabled", "on", "true", "1") and sys.platform.startswith("linux"):
        os.environ.setdefault("MUJOCO_GL", "egl")
        try:
            from mujoco.egl import GLContext as EGLContext
        except (ImportError, OSError) as exc:
            raise ActPhysError(
                f"cannot load the EGL OpenGL backend ({exc}). Install Mesa's EGL "
                "(libegl1, libgl1-mesa-dri) or set MUJOCO_GL=osmesa before starting Python."
            ) from None
        return EGLContext, "egl"
    if seen in ("disable", "disabled", "off", "false", "0"):
        raise ActPhysError(f"rendering is disabled by MUJOCO_GL={seen!r}; unset it or use egl")
    cls = getattr(gl_context, "GLContext", None)
    if cls is None:
        raise ActPhysError(f"mujoco has no OpenGL context for MUJOCO_GL={seen!r}")
    return cls, seen or "default"


class Renderer:
    """An off-screen MuJoCo renderer with its own GL context (see :func:`gl_backend`).

    Parameters
    ----------
    model : mujoco.MjModel
        Rendered as given; its off-screen buffer must be at least ``width × height``
        (:func:`render_frames` enlarges it on its copy).
    width, height : int, pixels
    max_geom : int, capacity of the scene (model geoms plus added lines)
    sky : bool, paint a sky gradient where nothing was drawn (unless the model has a
        skybox texture)
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        width: int,
        height: int,
        max_geom: int = 0,
        *,
        sky: bool = True,
    ) -> None:
        self._gl: Any = None
        self._ctx: mujoco.MjrContext | None = None
        if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
            raise InputError(
                f"image {width}x{height} exceeds the model's off-screen buffer "
                f"{model.vis.global_.offwidth}x{model.vis.global_.offheight}"
            )
        cls, self.backend = gl_backend()
        try:
            self._gl = cls(width, height)
            self._gl.make_current()
            self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        except Exception as exc:  # the GL stack's errors are not ours; say what to try
            self.close()
            raise ActPhysError(
                f"cannot create an OpenGL context with backend {self.backend!r}: {exc}. "
                "On a machine without a display set MUJOCO_GL=egl (or osmesa)."
            ) from exc
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        self.model = model
        self.sky = bool(sky)
        self._has_skybox = bool(
            np.any(model.tex_type == mujoco.mjtTexture.mjTEXTURE_SKYBOX) if model.ntex else False
        )
        self.width = int(width)
        self.height = int(height)
        self.scene = mujoco.MjvScene(model, maxgeom=max(max_geom, model.ngeom + 500))
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)

    def render(self) -> NDArray[np.uint8]:
        """(H, W, 3) uint8 image of the current ``scene``."""
        if self._ctx is None:
            raise InputError("render() called on a closed Renderer")
        self._gl.make_current()
        mujoco.mjr_render(self._rect, self.scene, self._ctx)
        buf = np.empty((self.height, self.width, 3), dtype=np.uint8)
        depth = np.empty((self.height, self.width), dtype=np.float32) if self.sky else None
        mujoco.mjr_readPixels(buf, depth, self._rect, self._ctx)
        if depth is not None and not self._has_skybox:
            _paint_sky(buf, depth)
        # OpenGL's first row is the bottom of the image.
        return np.ascontiguousarray(np.flipud(buf))

    def close(self) -> None:
        if self._ctx is not None and self._gl is not None:
            self._gl.make_current()
            self._ctx.free()
        self._ctx = None
        if self._gl is not None:
            self._gl.free()
        self._gl = None

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _paint_sky(buf: NDArray[np.uint8], depth: NDArray[np.float32]) -> None:
    """Fill background pixels (depth at the far plane) of a bottom-up ``buf`` with a
    vertical gradient: :data:`SKY_TOP` at the top row, :data:`SKY_HORIZON` at the
    lowest row that shows background (the horizon, for a floor seen from above)."""
    empty = depth >= 1.0 - 1e-6
    rows = np.flatnonzero(empty.any(axis=1))
    if rows.size == 0:
        return
    H = buf.shape[0]
    low = int(rows[0])
    s = np.clip((np.arange(H) - low) / max(H - 1 - low, 1), 0.0, 1.0)[:, None]
    rgb = (1 - s) * np.array(SKY_HORIZON) + s * np.array(SKY_TOP)
    col = np.broadcast_to((255 * rgb).astype(np.uint8)[:, None, :], buf.shape)
    buf[empty] = col[empty]


# ---------------------------------------------------------------------- model styling


def contact_body_ids(model: mujoco.MjModel) -> list[int]:
    """Ids of the bodies carrying a ``contact:<body>`` site, in id order."""
    ids = set()
    for i in range(model.nsite):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SITE, i) or ""
        if name.startswith(_CONTACT_PREFIX):
            ids.add(int(model.site_bodyid[i]))
    return sorted(ids)


def _body_ids(model: mujoco.MjModel, bodies: Sequence[str | int]) -> list[int]:
    out = []
    for b in bodies:
        if isinstance(b, int | np.integer):
            if not 0 < int(b) < model.nbody:
                raise InputError(f"body id {b} out of range 1..{model.nbody - 1}")
            out.append(int(b))
            continue
        i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, str(b))
        if i <= 0:
            names = [
                mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, k) for k in range(1, model.nbody)
            ]
            raise InputError(f"no body named {b!r} to highlight; bodies are {names}")
        out.append(i)
    return out


def _floor_geoms(model: mujoco.MjModel) -> list[int]:
    return [
        g
        for g in range(model.ngeom)
        if model.geom_bodyid[g] == 0 and int(model.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_PLANE)
    ]


def _has_texture(model: mujoco.MjModel, geom: int) -> bool:
    mat = int(model.geom_matid[geom])
    return mat >= 0 and bool(np.any(model.mat_texid[mat] >= 0))


def _incoming_bones(model: mujoco.MjModel, bodies: Sequence[int]) -> list[int]:
    """Capsule/cylinder geoms of each body's parent that end at the body, for bodies
    whose own geometry is small next to that bone (a spider's leg tip carries only a
    few-millimetre sphere; colouring it alone would be invisible)."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    by_body: dict[int, list[int]] = {}
    for g in range(model.ngeom):
        by_body.setdefault(int(model.geom_bodyid[g]), []).append(g)
    out = []
    line_types = (int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_CYLINDER))
    for b in bodies:
        parent = int(model.body_parentid[b])
        if parent == 0:
            continue
        own = max((float(model.geom_rbound[g]) for g in by_body.get(b, [])), default=0.0)
        for g in by_body.get(parent, []):
            if int(model.geom_type[g]) not in line_types:
                continue
            radius, half = float(model.geom_size[g, 0]), float(model.geom_size[g, 1])
            axis = data.geom_xmat[g].reshape(3, 3)[:, 2]
            ends = data.geom_xpos[g] + np.outer((-half, half), axis)
            near = np.min(np.linalg.norm(ends - data.xpos[b], axis=1)) <= radius + 1e-9
            if near and own < 0.5 * half:
                out.append(g)
    return out


def _styled_copy(
    model: mujoco.MjModel, width: int, height: int, highlight: Sequence[int]
) -> tuple[mujoco.MjModel, bool]:
    """A copy of ``model`` prepared for rendering, and whether to draw a floor grid."""
    m = copy.deepcopy(model)
    m.vis.global_.offwidth = max(int(m.vis.global_.offwidth), width)
    m.vis.global_.offheight = max(int(m.vis.global_.offheight), height)
    m.vis.quality.shadowsize = min(int(m.vis.quality.shadowsize), _MAX_SHADOW)
    hl = set(highlight)
    extra = set(_incoming_bones(m, sorted(hl)))
    for g in range(m.ngeom):
        body = int(m.geom_bodyid[g])
        if body == 0:
            continue
        if body in hl or g in extra:
            m.geom_rgba[g] = CONTACT_RGBA
            m.geom_matid[g] = -1  # a material would override the colour
        elif m.geom_matid[g] < 0 and np.allclose(m.geom_rgba[g], _DEFAULT_GREY):
            m.geom_rgba[g] = BODY_RGBA
    grid = False
    for g in _floor_geoms(m):
        if not _has_texture(m, g):
            m.geom_matid[g] = -1
            m.geom_rgba[g] = FLOOR_RGBA
            grid = True
    return m, grid


# ---------------------------------------------------------------------- camera


class CameraPath:
    """A free camera per frame: ``lookat`` (T, 3) m world, fixed ``distance`` (m),
    ``azimuth`` and ``elevation`` (degrees, MuJoCo's free-camera convention), and the
    grid spacing (m) that suits the character's size."""

    def __init__(
        self,
        lookat: NDArray[np.float64],
        distance: float,
        azimuth: float,
        elevation: float,
        grid: float,
    ) -> None:
        self.lookat = lookat
        self.distance = float(distance)
        self.azimuth = float(azimuth)
        self.elevation = float(elevation)
        self.grid = float(grid)

    def camera(self, t: int) -> mujoco.MjvCamera:
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = self.lookat[t]
        cam.distance = self.distance
        cam.azimuth = self.azimuth
        cam.elevation = self.elevation
        return cam


def _nice(x: float) -> float:
    """1, 2 or 5 × 10^k nearest below ``x``."""
    if x <= 0:
        return 1.0
    k = math.floor(math.log10(x))
    for f in (5.0, 2.0, 1.0):
        if f * 10**k <= x:
            return f * 10**k
    return 10**k


_CORNERS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)


class _Points:
    """World points that must stay in view: body origins and the corners of every body
    geom's bounding box (``geom_aabb``), per frame."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.bodies = np.arange(1, model.nbody)
        self.geoms = np.array(
            [g for g in range(model.ngeom) if model.geom_bodyid[g] != 0], dtype=np.int64
        )
        aabb = model.geom_aabb[self.geoms].reshape(-1, 6)
        self.local = aabb[:, None, :3] + _CORNERS[None] * aabb[:, None, 3:]  # (G, 8, 3)
        self.massive = float(model.body_mass[1:].sum()) > 0

    def pose(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """Set ``q``; return the whole-body centre of mass (3,), m."""
        d = self.data
        d.qpos[:] = q
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)
        return (d.subtree_com[0] if self.massive else d.xpos[self.bodies].mean(axis=0)).copy()

    def points(self) -> NDArray[np.float64]:
        """(P, 3) points of the current pose."""
        d = self.data
        g = self.geoms
        R = d.geom_xmat[g].reshape(-1, 3, 3)
        corners = d.geom_xpos[g][:, None, :] + np.einsum("gij,gkj->gki", R, self.local)
        return np.concatenate((d.xpos[self.bodies], corners.reshape(-1, 3)), axis=0)


def _smooth(x: NDArray[np.float64], sigma: float) -> NDArray[np.float64]:
    """Gaussian smoothing along time that keeps a linear trend at the ends (padding by
    point reflection), so a camera following steady travel does not lag at the ends."""
    from scipy.ndimage import gaussian_filter1d

    T = x.shape[0]
    if T < 3 or sigma <= 0:
        return x.copy()
    n = int(min(T - 1, math.ceil(4 * sigma)))
    left = 2 * x[0] - x[n:0:-1]
    right = 2 * x[-1] - x[-2 : -n - 2 : -1]
    padded = np.concatenate((left, x, right), axis=0)
    return gaussian_filter1d(padded, sigma, axis=0, mode="nearest")[n : n + T]


def camera_path(
    model: mujoco.MjModel,
    qpos: ArrayLike,
    *,
    fps: float = 30.0,
    width: int = 640,
    height: int = 480,
    elevation: float = -18.0,
    smooth_s: float = 0.3,
    fill: float = 0.85,
) -> CameraPath:
    """A camera that follows the character over the whole of ``qpos``.

    The lookat is the whole-body centre of mass smoothed in time (Gaussian, σ =
    ``smooth_s`` seconds) so gait bobbing does not shake the picture; the azimuth
    looks at the side of the direction of travel (or, for motion in place, of the
    body's long horizontal axis, its higher end taken as the front), turned 30° toward
    the front; the distance is the smallest that keeps every body point and geom
    bounding-box corner of every frame inside ``fill`` of the image, so the character
    stays the same size on screen throughout.
    """
    q = np.asarray(qpos, dtype=np.float64)
    T = q.shape[0]
    P = _Points(model)
    com = np.empty((T, 3))
    sample = set(np.linspace(0, T - 1, min(T, 200)).round().astype(int).tolist())
    samples = []
    for t in range(T):
        com[t] = P.pose(q[t])
        if t in sample:
            samples.append(P.points() - com[t])
    rel = np.stack(samples)  # (S, P, 3) sampled frames, relative to the CoM
    lookat = _smooth(com, smooth_s * fps)
    # Aim at the middle of the body's height, not its CoM (a standing human's CoM is
    # well below the middle of head-to-toe), so the frame is used evenly.
    lookat[:, 2] += float(np.median(0.5 * (rel[..., 2].max(axis=1) + rel[..., 2].min(axis=1))))

    travel = com[-1, :2] - com[0, :2]
    size = float(np.max(np.ptp(rel[len(rel) // 2], axis=0))) or 1.0
    if np.linalg.norm(travel) > 0.25 * size:
        d = travel / np.linalg.norm(travel)
    else:
        # Long horizontal axis of the body over the sampled frames.
        xy = rel[..., :2].reshape(-1, 2)
        w, v = np.linalg.eigh(xy.T @ xy)
        d = v[:, int(np.argmax(w))]
        # Face the front: the higher end of the long axis (a head is carried higher
        # than a tail tip), a guess that only picks which side is seen first.
        proj = xy @ d
        z = rel[..., 2].reshape(-1)
        hi_end, lo_end = proj > 0.5 * proj.max(), proj < 0.5 * proj.min()
        if hi_end.any() and lo_end.any() and z[lo_end].mean() > z[hi_end].mean():
            d = -d
    # Camera forward f with its image-right along d: f = (-d_y, d_x); azimuth is the
    # heading of f. +30° swings the camera toward the front of the motion.
    azimuth = math.degrees(math.atan2(d[0], -d[1])) + 30.0

    az, el = math.radians(azimuth), math.radians(elevation)
    fwd = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    fovy = math.radians(float(model.vis.global_.fovy))
    tan_v = math.tan(0.5 * fovy) * fill
    tan_h = tan_v * width / height
    basis = np.stack((right, up, fwd), axis=1)
    distance = 1e-3
    for t in range(T):
        P.pose(q[t])
        x, y, z = ((P.points() - lookat[t]) @ basis).T
        # A point at depth (distance + z) projects to x / (distance + z) in tangent units.
        need = np.maximum(np.abs(x) / tan_h, np.abs(y) / tan_v) - z
        distance = max(distance, float(need.max()))
    return CameraPath(lookat, distance, azimuth, elevation, _nice(size / 2.0))


def _aim_lights(model: mujoco.MjModel, data: mujoco.MjData, centre: NDArray[np.float64]) -> None:
    """Point directional lights straight down from above ``centre``.

    A vertical sun puts each body's shadow right under it, which is the cue for
    whether a foot touches the floor; oblique directional lights also leave shadow-map
    speckles on the floor in MuJoCo's renderer. Moving the light with the character
    keeps its shadow inside the light's shadow frustum when it travels far.
    """
    for i in range(model.nlight):
        if int(model.light_type[i]) != int(mujoco.mjtLightType.mjLIGHT_DIRECTIONAL):
            continue
        height = max(float(data.light_xpos[i, 2] - centre[2]), float(model.stat.extent))
        data.light_xpos[i] = (centre[0], centre[1], centre[2] + height)
        data.light_xdir[i] = (0.0, 0.0, -1.0)


def _add_grid(
    scene: mujoco.MjvScene, centre: NDArray[np.float64], spacing: float, reach: float
) -> None:
    """Grid lines on the floor (z = 0) around ``centre``, snapped to the world grid so
    they stay still while the camera moves."""
    n = int(min(60, max(2, math.ceil(reach / spacing))))
    cx = round(centre[0] / spacing) * spacing
    cy = round(centre[1] / spacing) * spacing
    lo, hi = -n * spacing, n * spacing
    z = 1e-3 * spacing  # just above the plane so the lines do not z-fight it
    rgba = np.array(GRID_RGBA, dtype=np.float32)
    for axis in (0, 1):
        for k in range(-n, n + 1):
            if scene.ngeom >= scene.maxgeom:
                return
            a = np.array([cx, cy, z])
            b = np.array([cx, cy, z])
            if axis == 0:
                a[0] += k * spacing
                b[0] += k * spacing
                a[1] += lo
                b[1] += hi
            else:
                a[1] += k * spacing
                b[1] += k * spacing
                a[0] += lo
                b[0] += hi
            g = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(
                g, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3), np.eye(3).ravel(), rgba
            )
            mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_LINE, 1.5, a, b)
            scene.ngeom += 1


# ---------------------------------------------------------------------- rendering


def render_frames(
    model: mujoco.MjModel,
    qpos: ArrayLike,
    *,
    width: int = 640,
    height: int = 480,
    camera: str | int = "track",
    highlight_bodies: Sequence[str | int] | None = None,
    frames: Sequence[int] | None = None,
    fps: float = 30.0,
    progress: bool = False,
) -> NDArray[np.uint8]:
    """Render ``qpos`` frames of ``model`` off-screen.

    Parameters
    ----------
    model : mujoco.MjModel
        Not modified: colours and buffer sizes are changed on a copy.
    qpos : (T, nq) float
    width, height : int, pixels
    camera : ``"track"`` (a free camera following the character, :func:`camera_path`),
        or the name or id of a camera in the model.
    highlight_bodies : body names or ids coloured :data:`CONTACT_RGBA`; ``None`` (the
        default) colours the bodies carrying ``contact:`` sites, ``()`` none.
    frames : indices into ``qpos`` to render (default all). The tracking camera is
        computed over all of ``qpos``, so a subset frames exactly as the full video.
    fps : frame rate of ``qpos``, used to smooth the tracking camera in seconds.
    progress : show a tqdm bar over frames.

    Returns
    -------
    (N, height, width, 3) uint8
    """
    q = np.asarray(qpos, dtype=np.float64)
    if q.ndim == 1:
        q = q[None]
    if q.ndim != 2 or q.shape[1] != model.nq:
        raise InputError(f"qpos must have shape (T, nq={model.nq}), got {np.shape(qpos)}")
    if q.shape[0] == 0:
        raise InputError("qpos has no frames")
    if not np.all(np.isfinite(q)):
        t = int(np.argmax(~np.all(np.isfinite(q), axis=1)))
        raise InputError(f"qpos is not finite at frame {t}")
    if not (16 <= int(width) <= 8192 and 16 <= int(height) <= 8192):
        raise InputError(f"image size must be 16..8192 pixels a side, got {width}x{height}")
    width, height = int(width), int(height)
    T = q.shape[0]
    idx = list(range(T)) if frames is None else [int(f) for f in frames]
    bad = [f for f in idx if not 0 <= f < T]
    if bad:
        raise InputError(f"frames {bad[:5]} out of range 0..{T - 1}")
    if not idx:
        raise InputError("no frames to render")
    cam_id = -1
    if camera != "track":
        if isinstance(camera, int | np.integer):
            cam_id = int(camera)
        else:
            cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, str(camera))
        if not 0 <= cam_id < model.ncam:
            names = [
                mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)
            ]
            raise InputError(f"no camera {camera!r}; use 'track' or one of the model's {names}")
    hl = contact_body_ids(model) if highlight_bodies is None else _body_ids(model, highlight_bodies)

    m, grid = _styled_copy(model, width, height, hl)
    path = camera_path(m, q, fps=fps, width=width, height=height)
    data = mujoco.MjData(m)
    opt = mujoco.MjvOption()
    opt.sitegroup[:] = 0  # contact sites would clutter; their bodies are coloured
    pert = mujoco.MjvPerturb()
    fixed = mujoco.MjvCamera()
    if cam_id >= 0:
        fixed.type = mujoco.mjtCamera.mjCAMERA_FIXED
        fixed.fixedcamid = cam_id
    out = np.empty((len(idx), height, width, 3), dtype=np.uint8)
    reach = 2.5 * path.distance
    iterator: Any = idx
    if progress:
        from tqdm import tqdm

        iterator = tqdm(idx, desc="render", unit="frame")
    with Renderer(m, width, height, max_geom=m.ngeom + 4 * 61 + 500) as r:
        r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = True
        r.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = True
        for n, t in enumerate(iterator):
            data.qpos[:] = q[t]
            mujoco.mj_kinematics(m, data)
            mujoco.mj_comPos(m, data)
            mujoco.mj_camlight(m, data)
            _aim_lights(m, data, path.lookat[t])
            cam = path.camera(t) if cam_id < 0 else fixed
            mujoco.mjv_updateScene(m, data, opt, pert, cam, mujoco.mjtCatBit.mjCAT_ALL, r.scene)
            if grid:
                _add_grid(r.scene, path.lookat[t], path.grid, reach)
            out[n] = r.render()
    return out


# ---------------------------------------------------------------------- outputs


def check_output_path(path: str | os.PathLike[str], *, sheet: bool = False) -> str:
    """The kind of output ``path`` asks for (``"mp4"``, ``"gif"`` or ``"png"``).

    Raises :class:`InputError` before any rendering for an unknown extension, for a
    sheet that is not a PNG, or for MP4 without a usable ffmpeg.
    """
    suffix = Path(path).suffix.lower()
    if suffix not in VIDEO_SUFFIXES + IMAGE_SUFFIXES:
        raise InputError(
            f"cannot write {str(path)!r}: output must end in "
            f"{', '.join(VIDEO_SUFFIXES + IMAGE_SUFFIXES)}"
        )
    if sheet and suffix != ".png":
        raise InputError(f"a contact sheet is a PNG; got {str(path)!r}")
    if suffix == ".mp4":
        _ffmpeg_exe()
    return suffix[1:]


def _ffmpeg_exe() -> str:
    try:
        import imageio_ffmpeg

        return imageio_ffmpeg.get_ffmpeg_exe()
    except Exception as exc:  # ImportError or RuntimeError("No ffmpeg exe could be found")
        raise InputError(
            f"writing .mp4 needs ffmpeg ({exc}); install imageio-ffmpeg, or write a .gif instead"
        ) from None


def _frames_array(frames: ArrayLike) -> NDArray[np.uint8]:
    f = np.asarray(frames)
    if f.ndim == 3:
        f = f[None]
    if f.ndim != 4 or f.shape[-1] != 3 or f.shape[0] == 0:
        raise InputError(f"frames must have shape (N, H, W, 3), got {f.shape}")
    if f.dtype != np.uint8:
        raise InputError(f"frames must be uint8, got {f.dtype}")
    return f


def write_video(frames: ArrayLike, path: str | os.PathLike[str], fps: float) -> Path:
    """Write (N, H, W, 3) uint8 ``frames`` as ``.mp4`` (H.264, yuv420p) or ``.gif``
    (looping) at ``fps``. Returns the path; nothing is left on failure."""
    import imageio.v3 as iio

    f = _frames_array(frames)
    kind = check_output_path(path)
    if kind == "png":
        raise InputError(f"{str(path)!r} is an image; use write_png or a .mp4/.gif path")
    if not (np.isfinite(fps) and fps > 0):
        raise InputError(f"fps must be positive, got {fps}")
    target = Path(path)
    with atomic_path(target) as tmp:
        if kind == "mp4":
            import imageio.v2 as iio2

            # yuv420p (what players accept) needs even sides: pad by edge rows/cols.
            ph, pw = f.shape[1] % 2, f.shape[2] % 2
            if ph or pw:
                f = np.pad(f, ((0, 0), (0, ph), (0, pw), (0, 0)), mode="edge")
            writer = iio2.get_writer(
                tmp,
                format="FFMPEG",
                mode="I",
                fps=float(fps),
                codec="libx264",
                pixelformat="yuv420p",
                quality=8,
                macro_block_size=1,
                ffmpeg_log_level="error",
            )
            try:
                for frame in f:
                    writer.append_data(frame)
            finally:
                writer.close()
        else:
            # GIF stores frame durations in ms (rounded to 10 ms by most players).
            iio.imwrite(tmp, f, extension=".gif", duration=1000.0 / float(fps), loop=0)
    return target


def write_png(frame: ArrayLike, path: str | os.PathLike[str]) -> Path:
    """Write one (H, W, 3) uint8 image as PNG. Returns the path."""
    import imageio.v3 as iio

    f = _frames_array(frame)
    if f.shape[0] != 1:
        raise InputError(f"write_png takes one image, got {f.shape[0]}")
    if Path(path).suffix.lower() != ".png":
        raise InputError(f"write_png writes .png files, got {str(path)!r}")
    target = Path(path)
    with atomic_path(target) as tmp:
        iio.imwrite(tmp, f[0], extension=".png")
    return target


def sheet_indices(num_frames: int, count: int) -> list[int]:
    """``count`` frame indices evenly spaced over ``num_frames`` (first and last
    included), without repeats."""
    if num_frames <= 0 or count <= 0:
        raise InputError(f"need frames and a positive count, got {num_frames}, {count}")
    count = min(count, num_frames)
    return sorted({int(x) for x in np.rint(np.linspace(0, num_frames - 1, count))})


def contact_sheet(
    frames: ArrayLike,
    cols: int | None = None,
    *,
    labels: Sequence[str] | None = None,
    gap: int = 4,
) -> NDArray[np.uint8]:
    """Tile (N, H, W, 3) uint8 ``frames`` into one image, ``cols`` per row.

    Each tile gets its label (e.g. ``"frame 12"``) drawn in its top-left corner. The
    result is ``(rows·H + (rows+1)·gap, cols·W + (cols+1)·gap, 3)`` with
    ``rows = ceil(N / cols)``; ``cols`` defaults to ``ceil(sqrt(N))``.
    """
    from PIL import Image, ImageDraw, ImageFont

    f = _frames_array(frames)
    N, H, W, _ = f.shape
    if cols is None:
        cols = math.ceil(math.sqrt(N))
    if cols <= 0:
        raise InputError(f"cols must be positive, got {cols}")
    if labels is not None and len(labels) != N:
        raise InputError(f"{len(labels)} labels for {N} frames")
    cols = min(cols, N)
    rows = math.ceil(N / cols)
    sheet = np.full((rows * H + (rows + 1) * gap, cols * W + (cols + 1) * gap, 3), 24, np.uint8)
    for n in range(N):
        r, c = divmod(n, cols)
        y, x = gap + r * (H + gap), gap + c * (W + gap)
        sheet[y : y + H, x : x + W] = f[n]
    if labels:
        img = Image.fromarray(sheet)
        draw = ImageDraw.Draw(img)
        size = max(10, H // 16)
        try:
            font: Any = ImageFont.load_default(size=size)
        except TypeError:  # Pillow < 10.1 has only the fixed bitmap font
            font = ImageFont.load_default()
        pad = max(2, size // 4)
        for n, text in enumerate(labels):
            r, c = divmod(n, cols)
            y, x = gap + r * (H + gap), gap + c * (W + gap)
            box = draw.textbbox((x + 2 * pad, y + 2 * pad), text, font=font)
            draw.rectangle((box[0] - pad, box[1] - pad, box[2] + pad, box[3] + pad), fill=(0, 0, 0))
            draw.text((x + 2 * pad, y + 2 * pad), text, fill=(255, 255, 255), font=font)
        sheet = np.asarray(img, dtype=np.uint8).copy()
    return sheet
