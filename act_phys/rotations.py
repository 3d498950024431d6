"""Rotation conversions: the only module that knows about scipy's xyzw order.

Quaternions are wxyz (MuJoCo's order) everywhere in act-phys. Every function here is
vectorised over leading axes: a quaternion array has shape ``(..., 4)``, a matrix array
``(..., 3, 3)``, a rotation vector ``(..., 3)`` and a 6D rotation ``(..., 6)``.

Euler angles follow the BVH convention: an order such as ``"ZYX"`` means intrinsic
rotations applied in the listed order, so ``R = Rz(a) @ Ry(b) @ Rx(c)`` for angles
``(a, b, c)`` given in that same order. All six Tait–Bryan orders are accepted (and the
proper Euler orders that scipy knows, such as ``"ZXZ"``).

The 6D representation is Zhou et al.'s: the first two *columns* of the rotation matrix,
concatenated ``[R[:, 0], R[:, 1]]``; decoding uses Gram–Schmidt. This is the layout
AnyTop and MDM use.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

__all__ = [
    "EULER_ORDERS",
    "axis_angle_to_quat",
    "euler_to_quat",
    "matrix_to_quat",
    "matrix_to_sixd",
    "quat_angle",
    "quat_canonical",
    "quat_conj",
    "quat_identity",
    "quat_mul",
    "quat_normalize",
    "quat_rotate",
    "quat_slerp",
    "quat_to_axis_angle",
    "quat_to_euler",
    "quat_to_matrix",
    "quat_to_sixd",
    "quat_to_xyzw",
    "sixd_to_matrix",
    "sixd_to_quat",
    "xyzw_to_quat",
]

Array = NDArray[np.float64]

#: The six Tait–Bryan orders BVH files use.
EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")


def _f64(x: ArrayLike) -> Array:
    return np.asarray(x, dtype=np.float64)


def quat_identity(shape: tuple[int, ...] = ()) -> Array:
    """Identity quaternions of shape ``shape + (4,)``."""
    q = np.zeros((*shape, 4))
    q[..., 0] = 1.0
    return q


def quat_normalize(q: ArrayLike) -> Array:
    """Unit quaternions ``(..., 4)``; a zero quaternion becomes the identity."""
    q = _f64(q)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    out = np.where(n > 0, q / np.where(n > 0, n, 1.0), 0.0)
    zero = n[..., 0] == 0
    if np.any(zero):
        out[zero] = (1.0, 0.0, 0.0, 0.0)
    return out


def quat_canonical(q: ArrayLike) -> Array:
    """The same rotations with ``w >= 0`` (the hemisphere MuJoCo prints)."""
    q = _f64(q)
    return np.where(q[..., :1] < 0, -q, q)


def quat_conj(q: ArrayLike) -> Array:
    """Conjugate (the inverse of a unit quaternion), ``(..., 4)``."""
    q = _f64(q)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_mul(a: ArrayLike, b: ArrayLike) -> Array:
    """Hamilton product ``a ⊗ b`` (apply ``b`` first, then ``a``), broadcasting."""
    a = _f64(a)
    b = _f64(b)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        axis=-1,
    )


def quat_rotate(q: ArrayLike, v: ArrayLike) -> Array:
    """Rotate vectors ``v (..., 3)`` by unit quaternions ``q (..., 4)``."""
    q = _f64(q)
    v = _f64(v)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quat_to_matrix(q: ArrayLike) -> Array:
    """Rotation matrices ``(..., 3, 3)`` from quaternions ``(..., 4)`` (normalised first)."""
    q = quat_normalize(q)
    w, x, y, z = np.moveaxis(q, -1, 0)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    m = np.empty((*q.shape[:-1], 3, 3))
    m[..., 0, 0] = 1 - 2 * (yy + zz)
    m[..., 0, 1] = 2 * (xy - wz)
    m[..., 0, 2] = 2 * (xz + wy)
    m[..., 1, 0] = 2 * (xy + wz)
    m[..., 1, 1] = 1 - 2 * (xx + zz)
    m[..., 1, 2] = 2 * (yz - wx)
    m[..., 2, 0] = 2 * (xz - wy)
    m[..., 2, 1] = 2 * (yz + wx)
    m[..., 2, 2] = 1 - 2 * (xx + yy)
    return m


def _from_scipy(r: Rotation, lead: tuple[int, ...]) -> Array:
    return r.as_quat(scalar_first=True).reshape(*lead, 4)


def matrix_to_quat(m: ArrayLike) -> Array:
    """Quaternions ``(..., 4)``, ``w >= 0``, from rotation matrices ``(..., 3, 3)``.

    Matrices that are not exactly orthonormal are projected to the nearest rotation.
    """
    m = _f64(m)
    lead = m.shape[:-2]
    q = _from_scipy(Rotation.from_matrix(m.reshape(-1, 3, 3)), lead)
    return quat_canonical(q)


def quat_to_xyzw(q: ArrayLike) -> Array:
    """wxyz → xyzw (scipy's and most robot-learning CSV order)."""
    return np.roll(_f64(q), -1, axis=-1)


def xyzw_to_quat(q: ArrayLike) -> Array:
    """xyzw → wxyz."""
    return np.roll(_f64(q), 1, axis=-1)


def _check_order(order: str) -> str:
    if not isinstance(order, str) or len(order) != 3 or set(order.upper()) - set("XYZ"):
        raise ValueError(f"Euler order must be three letters of X, Y, Z (got {order!r})")
    o = order.upper()
    if o[0] == o[1] or o[1] == o[2]:
        raise ValueError(f"Euler order {order!r} repeats an axis in adjacent places")
    return o


def euler_to_quat(angles: ArrayLike, order: str, *, degrees: bool = False) -> Array:
    """Quaternions from intrinsic Euler angles ``(..., 3)`` given in ``order``."""
    a = _f64(angles)
    if a.shape[-1:] != (3,):
        raise ValueError(f"Euler angles must have shape (..., 3), got {a.shape}")
    o = _check_order(order)
    lead = a.shape[:-1]
    r = Rotation.from_euler(o, a.reshape(-1, 3), degrees=degrees)
    return _from_scipy(r, lead)


def quat_to_euler(q: ArrayLike, order: str, *, degrees: bool = False) -> Array:
    """Intrinsic Euler angles ``(..., 3)`` in ``order`` from quaternions ``(..., 4)``."""
    q = quat_normalize(q)
    o = _check_order(order)
    lead = q.shape[:-1]
    r = Rotation.from_quat(q.reshape(-1, 4), scalar_first=True)
    import warnings

    with warnings.catch_warnings():
        # Gimbal lock is a property of the data, not an error: scipy still returns a
        # valid decomposition (third angle set to zero).
        warnings.simplefilter("ignore", UserWarning)
        e = r.as_euler(o, degrees=degrees)
    return e.reshape(*lead, 3)


def axis_angle_to_quat(rotvec: ArrayLike) -> Array:
    """Quaternions from rotation vectors ``(..., 3)`` (axis × angle in rad)."""
    v = _f64(rotvec)
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(x/2)/x with its series near zero keeps tiny rotations exact.
    small = angle < 1e-8
    k = np.where(small, 0.5 - angle**2 / 48.0, np.sin(half) / np.where(small, 1.0, angle))
    return np.concatenate((np.cos(half), v * k), axis=-1)


def quat_to_axis_angle(q: ArrayLike) -> Array:
    """Rotation vectors ``(..., 3)`` with angle in ``[0, π]`` from quaternions."""
    q = quat_canonical(quat_normalize(q))
    w = np.clip(q[..., :1], -1.0, 1.0)
    s = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, w)
    small = s < 1e-12
    k = np.where(small, 2.0 / np.where(w == 0, 1.0, w), angle / np.where(small, 1.0, s))
    return q[..., 1:] * k


def quat_angle(q: ArrayLike) -> Array:
    """Rotation angle in ``[0, π]`` of each quaternion, shape ``(...)``."""
    q = quat_normalize(q)
    s = np.linalg.norm(q[..., 1:], axis=-1)
    return 2.0 * np.arctan2(s, np.abs(q[..., 0]))


def matrix_to_sixd(m: ArrayLike) -> Array:
    """6D rotations ``(..., 6)``: the first two columns of ``m`` concatenated."""
    m = _f64(m)
    return np.concatenate((m[..., :, 0], m[..., :, 1]), axis=-1)


def sixd_to_matrix(d: ArrayLike) -> Array:
    """Rotation matrices from 6D rotations by Gram–Schmidt (columns x, y, z)."""
    d = _f64(d)
    if d.shape[-1:] != (6,):
        raise ValueError(f"6D rotations must have shape (..., 6), got {d.shape}")
    x = d[..., 0:3]
    y_raw = d[..., 3:6]
    x = x / np.linalg.norm(x, axis=-1, keepdims=True)
    z = np.cross(x, y_raw)
    z = z / np.linalg.norm(z, axis=-1, keepdims=True)
    y = np.cross(z, x)
    return np.stack((x, y, z), axis=-1)


def quat_to_sixd(q: ArrayLike) -> Array:
    """6D rotations ``(..., 6)`` from quaternions."""
    return matrix_to_sixd(quat_to_matrix(q))


def sixd_to_quat(d: ArrayLike) -> Array:
    """Quaternions (``w >= 0``) from 6D rotations."""
    return matrix_to_quat(sixd_to_matrix(d))


def quat_slerp(q0: ArrayLike, q1: ArrayLike, t: ArrayLike) -> Array:
    """Spherical interpolation from ``q0`` to ``q1`` at fraction ``t`` (broadcasting).

    Takes the short way round (flips ``q1`` onto ``q0``'s hemisphere first).
    """
    q0 = quat_normalize(q0)
    q1 = quat_normalize(q1)
    t = _f64(t)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_t = np.sin(theta)
    near = sin_t < 1e-9
    safe = np.where(near, 1.0, sin_t)
    w0 = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    w1 = np.where(near, t, np.sin(t * theta) / safe)
    return quat_normalize(w0 * q0 + w1 * q1)
