"""Symbolic forward kinematics of any MuJoCo model in CasADi.

:class:`CasadiKinematics` builds, once per (model, point set), CasADi SX Functions of
the body-fixed points' world positions as a function of a reference configuration and
a tangent increment, in the convention of :mod:`retarget.kinematics`:

``fk(qpos_ref (nq), delta (nv)) -> p (3P)`` with
``p = positions(mj_integratePos(qpos_ref, delta, 1))`` stacked point-major
(``[p0x, p0y, p0z, p1x, …]``).

The FK follows ``mj_kinematics`` joint by joint: a body's frame is its parent's frame
times its ``body_pos``/``body_quat``; each joint of the body, in order, moves it about
(hinge, ball) or along (slide) the joint's ``pos``/``axis`` in the current body frame;
hinge and slide values are taken relative to ``qpos0`` (the joint's ``ref``); a free
joint sets the body's world pose directly. Bodies without joints are welded. Mocap
bodies sit at their model pose (``mocap_pos`` defaults).

Rotation increments use Rodrigues' formula with a Taylor branch near zero, so values
and derivatives are exact and finite at ``delta = 0``.

The Functions are usable three ways:

- numerically through the :class:`~retarget.kinematics.Kinematics` methods, mapped over
  frames with threads (``f.map(T, "thread", 2)``), optionally from C code compiled with
  ``gcc`` into a shared library cached on disk;
- symbolically, by calling :attr:`CasadiKinematics.fk` (or :meth:`symbolic`) on SX or
  MX arguments inside a larger problem;
- through :attr:`CasadiKinematics.fk_jac` (positions and ``∂p/∂delta`` at any
  ``delta``) and :attr:`CasadiKinematics.jac0` (the same at ``delta = 0``, simplified).

Cache: ``$ACT_PHYS_CACHE/casadi/`` (default ``~/.cache/act_phys/casadi/``), one
``<model hash>_<points hash>.so`` per model and point set; the hash covers every model
quantity the FK reads, the points, the CasADi version and this module's FK version.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import casadi as ca
import mujoco
import numpy as np
from numpy.typing import ArrayLike

from act_phys._atomic import atomic_path
from act_phys.errors import InputError, ModelBuildError
from retarget.kinematics import Array, Kinematics, PointSet, _frames

__all__ = ["CasadiKinematics", "cache_dir", "model_hash", "points_hash", "symbolic_fk"]

#: Bumped whenever the generated FK changes, so stale compiled libraries are not reused.
FK_VERSION = "3"

_SMALL_ANGLE2 = 1e-6  # θ² below which Rodrigues' coefficients use their Taylor series


def cache_dir() -> Path:
    """``$ACT_PHYS_CACHE/casadi`` if the variable is set, else ``~/.cache/act_phys/casadi``."""
    root = os.environ.get("ACT_PHYS_CACHE")
    base = Path(root).expanduser() if root else Path.home() / ".cache" / "act_phys"
    return base / "casadi"


def _digest(arrays: list[np.ndarray]) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def model_hash(model: mujoco.MjModel) -> str:
    """Hash of every model quantity the symbolic FK depends on (16 hex digits)."""
    return _digest(
        [
            np.frombuffer(f"{FK_VERSION}/{ca.CasadiMeta.version()}".encode(), np.uint8),
            model.body_parentid,
            model.body_pos,
            model.body_quat,
            model.body_jntnum,
            model.body_jntadr,
            model.body_mocapid,
            model.jnt_type,
            model.jnt_qposadr,
            model.jnt_dofadr,
            model.jnt_pos,
            model.jnt_axis,
            model.qpos0,
            np.array([model.nq, model.nv]),
        ]
    )


def points_hash(points: PointSet) -> str:
    """Hash of a point set's bodies and local positions (16 hex digits)."""
    return _digest([points.bodies, points.local])


# --------------------------------------------------------------------------- SX algebra


def _skew(w: ca.SX) -> ca.SX:
    return ca.vertcat(
        ca.horzcat(0, -w[2], w[1]),
        ca.horzcat(w[2], 0, -w[0]),
        ca.horzcat(-w[1], w[0], 0),
    )


def _exp_so3(w: ca.SX) -> ca.SX:
    """Rotation matrix of the rotation vector ``w`` (Rodrigues), smooth at ``w = 0``."""
    th2 = ca.dot(w, w)
    small = th2 < _SMALL_ANGLE2
    # The "double where": the large-angle branch is evaluated at a harmless θ² = 1 when
    # θ is small, so no 0/0 (or its NaN derivative, which 0 * NaN would propagate
    # through reverse mode) ever appears, whatever AD mode a caller uses.
    th2_big = ca.if_else(small, 1.0, th2)
    th = ca.sqrt(th2_big)
    a = ca.if_else(small, 1 - th2 / 6 + th2**2 / 120, ca.sin(th) / th)
    b = ca.if_else(small, 0.5 - th2 / 24 + th2**2 / 720, (1 - ca.cos(th)) / th2_big)
    K = _skew(w)
    return ca.SX.eye(3) + a * K + b * (K @ K)


def _quat_matrix(q: ca.SX) -> ca.SX:
    """Rotation matrix of a (not necessarily unit) quaternion ``(w, x, y, z)``."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    s = 2 / (w * w + x * x + y * y + z * z)
    return ca.vertcat(
        ca.horzcat(1 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)),
        ca.horzcat(s * (x * y + w * z), 1 - s * (x * x + z * z), s * (y * z - w * x)),
        ca.horzcat(s * (x * z - w * y), s * (y * z + w * x), 1 - s * (x * x + y * y)),
    )


def _axis_angle_matrix(axis: np.ndarray, angle: ca.SX) -> ca.SX:
    K = ca.SX(_np_skew(axis))
    return ca.SX.eye(3) + ca.sin(angle) * K + (1 - ca.cos(angle)) * (K @ K)


def _np_skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]], dtype=np.float64)


def _np_quat_matrix(q: np.ndarray) -> np.ndarray:
    m = np.empty(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, np.float64))
    return m.reshape(3, 3)


def symbolic_fk(model: mujoco.MjModel, points: PointSet, qpos_ref: ca.SX, delta: ca.SX) -> ca.SX:
    """World positions ``(3P, 1)`` of ``points`` at ``integrate(qpos_ref, delta)``, in SX.

    Parameters
    ----------
    model : mujoco.MjModel
    points : PointSet
    qpos_ref : SX (nq, 1)
        Reference configuration (quaternions need not be unit).
    delta : SX (nv, 1)
        Tangent increment (see :mod:`retarget.kinematics`).
    """
    jt = mujoco.mjtJoint
    needed = np.zeros(model.nbody, dtype=bool)
    for b in points.bodies:
        while b > 0 and not needed[b]:
            needed[b] = True
            b = model.body_parentid[b]
    R: dict[int, ca.SX] = {0: ca.SX.eye(3)}
    x: dict[int, ca.SX] = {0: ca.SX.zeros(3, 1)}
    for b in range(1, model.nbody):
        if not needed[b]:
            continue
        parent = int(model.body_parentid[b])
        j0, nj = int(model.body_jntadr[b]), int(model.body_jntnum[b])
        if nj and model.jnt_type[j0] == jt.mjJNT_FREE:
            if nj != 1:  # MuJoCo's compiler forbids this; guard against hand-made models
                raise ModelBuildError("a free joint must be its body's only joint")
            qa, va = int(model.jnt_qposadr[j0]), int(model.jnt_dofadr[j0])
            xb = qpos_ref[qa : qa + 3] + delta[va : va + 3]
            Rb = _quat_matrix(qpos_ref[qa + 3 : qa + 7]) @ _exp_so3(delta[va + 3 : va + 6])
        else:
            xb = x[parent] + R[parent] @ ca.DM(model.body_pos[b])
            Rb = R[parent] @ ca.DM(_np_quat_matrix(model.body_quat[b]))
            for j in range(j0, j0 + nj):
                qa, va, t = int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j]), model.jnt_type[j]
                jpos = ca.DM(model.jnt_pos[j])
                axis = np.asarray(model.jnt_axis[j], np.float64)
                if t == jt.mjJNT_SLIDE:
                    s = qpos_ref[qa] + delta[va] - model.qpos0[qa]
                    xb = xb + Rb @ ca.DM(axis) * s
                    continue
                anchor = xb + Rb @ jpos
                if t == jt.mjJNT_HINGE:
                    angle = qpos_ref[qa] + delta[va] - model.qpos0[qa]
                    Rb = Rb @ _axis_angle_matrix(axis, angle)
                elif t == jt.mjJNT_BALL:
                    Rb = Rb @ _quat_matrix(qpos_ref[qa : qa + 4]) @ _exp_so3(delta[va : va + 3])
                else:
                    raise ModelBuildError(f"joint {j}: a free joint must come first in its body")
                xb = anchor - Rb @ jpos
        R[b], x[b] = Rb, xb
    pairs = zip(points.bodies.tolist(), points.local, strict=True)
    out = [x[b] + R[b] @ ca.DM(loc) for b, loc in pairs]
    return ca.vertcat(*out) if out else ca.SX.zeros(0, 1)


# --------------------------------------------------------------------------- compile


def _compile(functions: list[ca.Function], so_path: Path, flags: tuple[str, ...]) -> None:
    """Generate C for ``functions`` into one shared library at ``so_path`` (atomically)."""
    gcc = shutil.which("gcc") or shutil.which("cc")
    if gcc is None:
        raise InputError("compile=True needs gcc (or cc) on PATH")
    with tempfile.TemporaryDirectory(prefix="act_phys_casadi_") as tmp:
        cg = ca.CodeGenerator("fk.c", {"with_header": False})
        for f in functions:
            cg.add(f)
        cg.generate(tmp + os.sep)
        with atomic_path(so_path) as out:
            cmd = [gcc, *flags, "-shared", "-fPIC", str(Path(tmp) / "fk.c"), "-o", str(out), "-lm"]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                raise InputError(f"compiling the kinematics failed: {proc.stderr[-2000:]}")


# --------------------------------------------------------------------------- Kinematics


class CasadiKinematics(Kinematics):
    """:class:`~retarget.kinematics.Kinematics` from symbolic CasADi FK of any MjModel.

    Parameters
    ----------
    model : mujoco.MjModel
        Free, ball, hinge and slide joints; any number of joints per body.
    points : PointSet
    compile : bool or None
        ``True``: evaluate from C code compiled with gcc (built once, cached on disk).
        ``False``: CasADi's SX virtual machine. ``None`` (default): the cached library
        if one exists, else the SX machine. Compiling is never implicit because it pays
        only for long workloads: measured (benchmarks/bench_kinematics.py, 2 shared
        cores) the break-even against the SX machine is ~46,000 frame evaluations for
        the fox (49 joints, gcc -O3 85 s, 139 vs 1,995 µs per frame) and ~90,000-370,000
        for the G1 (gcc -O1 10 s / -O3 24 s, 27-36 vs 90 µs), i.e. a 1,000-frame clip
        through 50-400 Jacobian passes; it does not fall with model size (gcc time grows
        with the code as fast as the per-frame saving). Once built, a library is reused
        by every later session.
    threads : int
        Threads for evaluations mapped over frames.
    cflags : tuple of str
        Compiler flags (``-O3`` as asked; ``-O1`` compiles several times faster at a
        small cost in speed).
    cache : str or Path, optional
        Folder for compiled libraries; default :func:`cache_dir`.

    Attributes
    ----------
    fk : casadi.Function
        ``(qpos_ref[nq], delta[nv]) -> (p[3P])``, SX. Call it on SX/MX to embed the FK.
    fk_jac : casadi.Function
        ``(qpos_ref, delta) -> (p[3P], J[3P x nv])`` with ``J = ∂p/∂delta`` at ``delta``.
    jac0 : casadi.Function
        ``(qpos_ref) -> (p[3P], J[3P x nv])`` at ``delta = 0`` (simplified).
    compiled : bool
        Whether numeric evaluations run compiled code.
    setup_seconds : dict
        Wall time of the symbolic build, and of compilation or library loading.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        points: PointSet,
        *,
        compile: bool | None = None,
        threads: int = 2,
        cflags: tuple[str, ...] = ("-O3",),
        cache: str | os.PathLike[str] | None = None,
    ) -> None:
        super().__init__(model, points)
        self.threads = max(1, int(threads))
        t0 = time.perf_counter()
        q = ca.SX.sym("qpos_ref", self.nq)
        d = ca.SX.sym("delta", self.nv)
        p = symbolic_fk(model, points, q, d)
        J = ca.jacobian(p, d)
        self.fk = ca.Function("fk", [q, d], [p], ["qpos_ref", "delta"], ["p"])
        self.fk_jac = ca.Function("fk_jac", [q, d], [p, J], ["qpos_ref", "delta"], ["p", "J"])
        # Substituting delta = 0 lets SX fold the Taylor branches and zero products away.
        p0, J0 = self.fk_jac(q, ca.SX.zeros(self.nv))
        self.jac0 = ca.Function("jac0", [q], [p0, J0], ["qpos_ref"], ["p", "J"])
        # Numeric twins for the Kinematics methods, J transposed: CasADi stores column-
        # major, so mapped over frames the position buffer *is* a C-ordered (T, P, 3)
        # array and J's nonzeros come frame by frame, scattered into (T, P, 3, nv) with
        # one numpy assignment (DM -> numpy conversion costs more than the evaluation,
        # and dense outputs made gcc 3-8x slower).
        JT = J0.T
        self._num = {
            "pos": ca.Function("act_phys_pos0", [q], [ca.densify(p0)]),
            "jac": ca.Function("act_phys_jac0", [q], [ca.densify(p0), JT]),
        }
        rows, cols = JT.sparsity().get_triplet()
        self._jac_nnz = JT.nnz()
        self._jac_flat = np.asarray(cols, np.int64) * self.nv + np.asarray(rows, np.int64)
        self.setup_seconds = {"symbolic": time.perf_counter() - t0}
        self.n_ops = int(self._num["jac"].n_instructions())

        flags = _digest([np.frombuffer(" ".join(cflags).encode(), np.uint8)])[:6]
        name = f"{model_hash(model)}_{points_hash(points)}_{flags}.so"
        self.library = Path(cache or cache_dir()) / name
        if compile is None:
            compile = self.library.exists()
        self.compiled = bool(compile)
        if self.compiled:
            t0 = time.perf_counter()
            if not self.library.exists():
                _compile(list(self._num.values()), self.library, tuple(cflags))
                self.setup_seconds["compile"] = time.perf_counter() - t0
            self._num = {k: ca.external(f.name(), str(self.library)) for k, f in self._num.items()}
            self.setup_seconds["load"] = time.perf_counter() - t0
        self._maps: dict[tuple[str, int], ca.Function] = {}

    def symbolic(self, qpos_ref, delta):
        """``fk(qpos_ref, delta)`` on SX/MX/DM arguments: the ``(3P, 1)`` stacked positions."""
        return self.fk(qpos_ref, delta)

    def _mapped(self, name: str, T: int) -> ca.Function:
        key = (name, T)
        f = self._maps.get(key)
        if f is None:
            base = self._num[name]
            n = min(self.threads, T)
            f = base if T == 1 else base.map(T, "thread", n) if n > 1 else base.map(T)
            if len(self._maps) > 32:  # many clip lengths: keep memory bounded
                self._maps.clear()
            self._maps[key] = f
        return f

    def _eval(self, name: str, q: Array, shapes: list[tuple[int, ...]]) -> list[Array]:
        q = np.ascontiguousarray(q)
        outs = [np.empty(s) for s in shapes]
        buf, trigger = self._mapped(name, q.shape[0]).buffer()
        # Zero-copy: CasADi reads and writes numpy's memory. (The stubs want a size
        # argument; the documented call is the memoryview alone, which sizes itself.)
        buf.set_arg(0, memoryview(q))  # type: ignore[call-arg, arg-type]
        for i, o in enumerate(outs):
            buf.set_res(i, memoryview(o))  # type: ignore[call-arg, arg-type]
        trigger()
        return outs

    def positions(self, qpos: ArrayLike) -> Array:
        q, single = _frames(qpos, self.nq, "qpos")
        T, P = q.shape[0], self.n_points
        (p,) = self._eval("pos", q, [(T, P, 3)])
        return p[0] if single else p

    def jacobians(self, qpos: ArrayLike) -> tuple[Array, Array]:
        q, single = _frames(qpos, self.nq, "qpos")
        T, P = q.shape[0], self.n_points
        p, nz = self._eval("jac", q, [(T, P, 3), (T, self._jac_nnz)])
        flat = np.zeros((T, 3 * P * self.nv))
        flat[:, self._jac_flat] = nz
        J = flat.reshape(T, P, 3, self.nv)
        return (p[0], J[0]) if single else (p, J)
