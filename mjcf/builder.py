"""Skeleton (+ skinned mesh, + reference motions) → MuJoCo articulated body.

:func:`build` assembles the model through ``mujoco.MjSpec`` only:

1. bodies and joints by the conventions of :mod:`mjcf.joint_map` (a body per skeleton
   joint, free root, ball or hinge triple, optional slides);
2. geometry (:mod:`mjcf.geometry`: capsules fitted to the skin, kept above it where
   it meets the floor in the reference motions), masses from volume × density with an
   optional total-mass rescale (:mod:`mjcf.inertia`);
3. joint ranges (:mod:`mjcf.limits`);
4. contact bodies with a ``contact:<body>`` site each (:mod:`mjcf.contacts`), end-site
   sites, the character's scale as the custom numeric ``act_phys_scale``;
5. a floor, a light and a camera that tracks the character's centre of mass;
6. collision filtering (:mod:`mjcf.collision`): pairs touching at rest, then pairs
   in contact in any frame of the reference motions;
7. optional position actuators and, always, a small joint armature
   (:mod:`mjcf.actuators`); the integrator is ``implicitfast``.

Every element's ``info`` is the skeleton joint it comes from, so when MuJoCo refuses
the model the :class:`~act_phys.errors.ModelBuildError` names that joint.

``qpos0`` is the rest pose standing on the floor: the root body's spec ``pos``/``quat``
are the rest root placement lifted so the lowest geometry point is at z = 0 (MuJoCo's
free joint takes the body's world pose from qpos, so this only chooses ``qpos0``;
``qpos[0:7] = root_pos, R_local[root]`` as everywhere).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from act_phys.asset import SkinnedAsset
from act_phys.checks.base import CONTACT_SITE_PREFIX, SCALE_NUMERIC
from act_phys.errors import InputError, ModelBuildError, MotionError
from act_phys.motion import Motion
from act_phys.rotations import matrix_to_quat
from act_phys.skeleton import Skeleton
from mjcf.actuators import add_actuators, armature, servos
from mjcf.collision import ExcludedPair, reference_overlaps, rest_overlaps, self_contacts
from mjcf.contacts import ContactBody, detect_contact_bodies
from mjcf.geometry import Geometry, Part, SkinFloorFix, fit_geometry, fit_to_skin
from mjcf.inertia import Solid, placeholder_inertia, union_shares
from mjcf.joint_map import JointMap, add_joints, make_joint_map, sanitize_names
from mjcf.options import BuildOptions

__all__ = ["Built", "build", "varying_translations"]

_BONE_RGBA = (0.78, 0.62, 0.45, 1.0)
_TIP_RGBA = (0.7, 0.55, 0.4, 1.0)
_CONTACT_SITE_RGBA = (0.9, 0.15, 0.15, 1.0)
_END_SITE_RGBA = (0.2, 0.6, 0.9, 1.0)
#: Site groups: contact sites are visible by default (group 2), end sites are not (3).
_CONTACT_SITE_GROUP = 2
_END_SITE_GROUP = 3


@dataclass(frozen=True, eq=False)
class Built:
    """A built model.

    ``spec`` is the editable ``mujoco.MjSpec``, ``model`` its compiled ``MjModel``,
    ``joint_map`` the Motion ↔ qpos map and ``info`` a JSON-ready report (keys in
    :func:`build`). ``meshes`` maps each mesh asset name to its (vertices, faces) in
    the mesh's frame, for writing files beside the XML.
    """

    spec: mujoco.MjSpec
    model: mujoco.MjModel
    joint_map: JointMap
    info: dict[str, Any]
    contact_bodies: tuple[ContactBody, ...] = ()
    excluded_pairs: tuple[ExcludedPair, ...] = ()
    meshes: dict[str, tuple[NDArray[np.float64], NDArray[np.int64]]] = field(default_factory=dict)

    def save(self, path: Any) -> Any:
        """Write ``model.xml``, mesh assets and ``joint_map.json`` into folder ``path``
        (see :func:`mjcf.export.write_model_folder`)."""
        from mjcf.export import write_model_folder

        return write_model_folder(self, path)


# ---------------------------------------------------------------------- helpers


_ELEMENT_RE = re.compile(r"Element name '(?P<name>.*)', id (?P<id>-?\d+)(?:, (?P<info>.*))?$", re.S)


def _compile(spec: mujoco.MjSpec, stage: str) -> mujoco.MjModel:
    """Compile, turning MuJoCo's error into a ModelBuildError naming the source joint
    (the ``info`` of the element MuJoCo quotes)."""
    try:
        return spec.compile()
    except ValueError as exc:
        msg = str(exc).strip()
        first = msg.splitlines()[0] if msg else "compile failed"
        first = first.removeprefix("Error: ").strip()
        joint = None
        m = _ELEMENT_RE.search(msg)
        if m:
            joint = (m.group("info") or "").strip() or m.group("name") or None
        raise ModelBuildError(f"MuJoCo refused the model ({stage}): {first}", joint=joint) from exc


def varying_translations(
    skeleton: Skeleton, motions: Sequence[Motion], tol: float
) -> tuple[list[bool], NDArray[np.float64]]:
    """Which joints' local translations move away from their rest offsets by more than
    ``tol`` m in any motion; and each joint's largest deviation (m). Never the root."""
    J = skeleton.num_joints
    dev = np.zeros(J)
    for m in motions:
        if m.translations is None or m.num_frames == 0:
            continue
        d = np.linalg.norm(m.translations - skeleton.offsets[None], axis=-1).max(axis=0)
        dev = np.maximum(dev, d)
    dev[0] = 0.0
    return [bool(j > 0 and dev[j] > tol) for j in range(J)], dev


def _check_inputs(
    skeleton: Skeleton, asset: SkinnedAsset | None, motions: Sequence[Motion]
) -> list[Motion]:
    if not isinstance(skeleton, Skeleton):
        raise InputError(f"skeleton must be a Skeleton, got {type(skeleton).__name__}")
    if asset is not None:
        if not isinstance(asset, SkinnedAsset):
            raise InputError(f"asset must be a SkinnedAsset, got {type(asset).__name__}")
        if asset.skeleton is not skeleton and asset.skeleton.names != skeleton.names:
            raise InputError("the asset is skinned to a different skeleton")
    if isinstance(motions, Motion):
        motions = [motions]
    out = []
    for i, m in enumerate(motions):
        if not isinstance(m, Motion):
            raise InputError(f"motion {i} is a {type(m).__name__}, not a Motion")
        if m.skeleton is not skeleton and (
            m.skeleton.names != skeleton.names
            or not np.array_equal(m.skeleton.parents, skeleton.parents)
        ):
            raise MotionError(f"motion {i} ({m.name!r}) is on a different skeleton")
        out.append(m)
    return out


def _limits(skeleton: Skeleton, motions: list[Motion], options: BuildOptions) -> tuple[Any, str]:
    """The JointLimits to apply (or None) and a one-line description of their source."""
    spec = options.limits
    if spec == "none":
        return None, "none"
    from mjcf.limits import resolve_limits

    if spec == "auto" and not motions:
        return None, "none (limits 'auto' but no reference motions: joints are free)"
    lim = resolve_limits(skeleton, motions, spec, joint_type=options.joint_type)
    if lim is None:
        return None, "none"
    return lim, lim.source or str(spec)


def _apply_limits(joints: list[mujoco.MjsJoint], jm: JointMap, j: int, limits: Any) -> int:
    """Write skeleton joint ``j``'s range onto its rotation joints; returns how many
    MuJoCo joints were limited."""
    name = jm.skeleton.names[j]
    rot = joints[3 * jm.slides[j] :]
    n = 0
    if jm.joint_type == "ball":
        if name in limits.hinge:
            raise InputError(
                f"joint {name!r}: per-axis (hinge) limits need joint_type='hinge3'; a ball "
                "joint takes a cone angle"
            )
        angle = limits.ball.get(name)
        if angle is not None:
            rot[0].range = [0.0, float(min(angle, math.pi))]
            rot[0].limited = mujoco.mjtLimited.mjLIMITED_TRUE
            n += 1
        return n
    rows = limits.hinge.get(name)
    lim_order = limits.orders.get(name, jm.orders[j])
    if rows is None and name in limits.ball:
        # A cone on a hinge triple: the box [-a, a] on every axis (as mjcf.limits.merge).
        a = float(limits.ball[name])
        rows, lim_order = np.array([[-a, a]] * 3), jm.orders[j]
    if rows is None:
        return 0
    for k, axis in enumerate(jm.orders[j]):
        lo, hi = rows[lim_order.index(axis)]
        if np.isfinite(lo) and np.isfinite(hi):
            rot[k].range = [float(lo), float(hi)]
            rot[k].limited = mujoco.mjtLimited.mjLIMITED_TRUE
            n += 1
        else:
            rot[k].limited = mujoco.mjtLimited.mjLIMITED_FALSE
    return n


def _camera_pose(points: NDArray[np.float64], extent: float) -> tuple[NDArray, NDArray]:
    """World position and rotation (3, 3; columns = camera x, y, z) of a camera that
    looks at the rest pose from the side, across its longest horizontal axis."""
    c = points.mean(axis=0)
    xy = points[:, :2] - c[:2]
    if len(xy) >= 2 and np.ptp(xy, axis=0).max() > 0:
        w, v = np.linalg.eigh(xy.T @ xy)
        major = v[:, int(np.argmax(w))]
    else:
        major = np.array([1.0, 0.0])
    side = np.array([-major[1], major[0], 0.0])
    if side[1] > 0:  # prefer looking from −Y (MuJoCo's default viewpoint) when symmetric
        side = -side
    dist = 1.6 * max(extent, 1e-3)
    pos = c + dist * side + np.array([0.0, 0.0, 0.45 * dist])
    z = pos - c
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 0.0, 1.0], z)
    if np.linalg.norm(x) < 1e-9:
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return pos, np.stack((x, y, z), axis=1)


def _solid(part: Part, R0: NDArray[np.float64], p0: NDArray[np.float64]) -> Solid:
    """A part in the world frame of the rest pose."""
    R, p = R0[part.body], p0[part.body]
    if part.hull is not None:
        return Solid(p, p, hull=np.asarray(part.hull.vertices) @ R.T + p)
    return Solid(R @ part.start + p, R @ part.end + p, part.radius)


def _geom_name(jm: JointMap, part: Part) -> str:
    body = jm.body_names[part.body]
    return f"{body}/{part.target}" if part.kind != "tip" else f"{body}/tip"


# ---------------------------------------------------------------------- build


def build(
    skeleton: Skeleton,
    asset: SkinnedAsset | None = None,
    motions: Sequence[Motion] = (),
    options: BuildOptions | None = None,
) -> Built:
    """Build a MuJoCo model of ``skeleton``.

    Parameters
    ----------
    skeleton : Skeleton
    asset : SkinnedAsset, optional
        Its rest mesh and skin weights fit the capsules and hulls.
    motions : sequence of Motion
        Reference motions on ``skeleton`` (e.g. every clip of an asset), taken as clean
        ground truth: joint limits, contact detection, which joints get slide joints,
        the skin floor and which body pairs may touch are inferred from them.
    options : BuildOptions

    Returns
    -------
    Built
        ``info`` keys: ``name``, ``joint_type``, ``geometry``, ``scale_m``,
        ``num_bodies``, ``num_geoms``, ``num_joints``, ``nq``, ``nv``, ``total_mass_kg``,
        ``body_mass_kg`` ({body: kg}), ``density_kg_m3`` (after any rescale),
        ``mass_scale``, ``volume_m3`` (union of the geoms, overlaps counted once),
        ``geom_volume_sum_m3``, ``massless_bodies``, ``radii_source``, ``geoms`` ([{name, body,
        type, radius_m, radius_source, axis}]), ``skipped_bones`` ([{body, target, reason}]),
        ``contact_bodies`` ([{body, reason, rest_clearance_m, near_ground_fraction,
        point}]), ``excluded_pairs`` ({parent_child, rest_overlap, reference_overlap,
        pairs: [{body1, body2, reason, distance_m}]}), ``skin_floor`` ({applied,
        tolerance_m, changed_parts, fixes: [{body, target, radius_before_m,
        radius_after_m, moved_m, violation_m, motion, frame}]}), ``limits`` ({source,
        limited_joints}),
        ``slide_joints`` ([joint]), ``max_translation_deviation_m`` ({joint: m}),
        ``renamed`` ({joint: body}), ``actuators`` (count), ``rest_lift_m``,
        ``options``.

    Raises
    ------
    InputError, MotionError
        Inconsistent inputs (hull geometry without a mesh, a motion on another skeleton).
    ModelBuildError
        MuJoCo refused the model; ``.joint`` names the skeleton joint.
    """
    options = options or BuildOptions()
    motions = _check_inputs(skeleton, asset, motions)
    raw_motions = list(motions)  # as animated: the skin is skinned along these
    # The same folding JointMap.to_qpos applies: slides, contacts and limits are
    # decided on the motions as the model will carry them.
    motions = [m.fold_translations() for m in motions]
    if options.geometry == "hull" and asset is None:
        raise InputError("hull geometry needs a skinned mesh (an asset); use geometry='capsule'")
    sk = skeleton
    J = sk.num_joints
    s = sk.scale

    # ------------------------------------------------------------ joints and names
    if options.translations == "auto":
        slides, deviation = varying_translations(sk, motions, options.translation_tol * s)
        tol = options.translation_tol * s
    else:
        slides, deviation = [False] * J, varying_translations(sk, motions, 0.0)[1]
        tol = None
    body_names = sanitize_names(sk.names)
    jm = make_joint_map(sk, options.joint_type, slides, translation_tol=tol, body_names=body_names)

    # ------------------------------------------------------------ geometry and mass
    geo: Geometry = fit_geometry(
        sk,
        asset,
        geometry=options.geometry,
        percentile=options.radius_percentile,
        max_faces=options.hull_max_faces,
    )
    skin_fixes: list[SkinFloorFix] = []
    if asset is not None and options.skin_floor:
        tol_skin = options.skin_floor_tolerance * s
        geo, skin_fixes = fit_to_skin(
            geo, sk, asset, raw_motions, tolerance=tol_skin, near=tol_skin
        )
    massless = [j for j in range(J) if not geo.of_body(j)]
    R0, p0 = sk.rest_transforms()
    shares = union_shares([_solid(part, R0, p0) for part in geo.parts])
    volumes = np.array([part.volume for part in geo.parts])
    ph_volume = placeholder_inertia(s, 1.0)[0]  # a placeholder's mass per unit density
    raw_mass = options.density * (float(shares.sum()) + ph_volume * len(massless))
    mass_scale = 1.0 if options.total_mass is None else options.total_mass / raw_mass
    density = options.density * mass_scale
    # Each geom's density makes its mass density × its share of the union.
    geom_density = {
        id(part): density * sh / v for part, sh, v in zip(geo.parts, shares, volumes, strict=True)
    }

    limits, limits_source = _limits(sk, motions, options)
    if limits is not None and hasattr(limits, "check_skeleton"):
        limits.check_skeleton(sk)

    contacts = detect_contact_bodies(
        sk, geo, motions, asset=asset, override=options.contact_bodies, body_names=body_names
    )

    # ------------------------------------------------------------ the spec
    spec = mujoco.MjSpec()
    name = sk.source.path.rsplit("/", 1)[-1].rsplit(".", 1)[0] if sk.source.path else ""
    spec.modelname = name or "act_phys_character"
    spec.compiler.degree = False
    # Only a point-sized skeleton (scale at its 1 mm floor) comes near MuJoCo's minimum
    # body mass and inertia; these bounds keep it compilable and touch nothing else.
    spec.compiler.boundmass = 1e-9
    spec.compiler.boundinertia = 1e-12
    # Position servos and contacts on light distal bodies are stiff: MuJoCo's
    # recommended implicit-in-velocity integrator keeps them stable where Euler is not.
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.visual.global_.offwidth = 1920
    spec.visual.global_.offheight = 1080
    spec.add_numeric(name=SCALE_NUMERIC, data=[float(s)], size=1)

    world_pts = []
    for part in geo.parts:
        pts, rad = part.sample_points()
        w = pts @ R0[part.body].T + p0[part.body]
        world_pts.append(np.concatenate((w, w - np.c_[np.zeros((len(w), 2)), rad])))
    all_pts = np.concatenate(world_pts) if world_pts else p0
    lift = -float(all_pts[:, 2].min()) if options.floor else 0.0

    if options.floor:
        tex = spec.add_texture(
            name="act_phys_grid",
            type=mujoco.mjtTexture.mjTEXTURE_2D,
            builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
            rgb1=[0.32, 0.36, 0.40],
            rgb2=[0.24, 0.27, 0.30],
            mark=mujoco.mjtMark.mjMARK_EDGE,
            markrgb=[0.6, 0.6, 0.6],
            width=256,
            height=256,
        )
        mat = spec.add_material(name="act_phys_grid", texrepeat=[2.0 / s, 2.0 / s], texuniform=True)
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
        spec.worldbody.add_geom(
            name="floor",
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[0.0, 0.0, 0.05 * s],
            material="act_phys_grid",
        )
    top = float(all_pts[:, 2].max()) + lift
    spec.worldbody.add_light(
        name="sun",
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        pos=[0.0, 0.0, top + 4.0 * s],
        dir=[0.3, 0.2, -1.0],
        diffuse=[0.7, 0.7, 0.7],
        castshadow=True,
    )

    total_mass = raw_mass * mass_scale
    arm_rot = armature(total_mass, s)
    arm_slide = armature(total_mass, s, slide=True)
    bodies: list[mujoco.MjsBody] = []
    joints_of: list[list[mujoco.MjsJoint]] = []
    n_limited = 0
    meshes: dict[str, tuple[NDArray[np.float64], NDArray[np.int64]]] = {}
    geoms_info: list[dict[str, Any]] = []
    root_pos = sk.offsets[0] + np.array([0.0, 0.0, lift])
    for j in range(J):
        src = sk.names[j]
        if j == 0:
            b = spec.worldbody.add_body(
                name=body_names[0], pos=root_pos, quat=sk.rest_local_rotations[0]
            )
        else:
            b = bodies[int(sk.parents[j])].add_body(
                name=body_names[j], pos=sk.offsets[j], quat=sk.rest_local_rotations[j]
            )
        b.info = src
        js = add_joints(b, jm, j)
        for jt in js[1:] if j == 0 else js:
            jt.armature = arm_slide if jt.type == mujoco.mjtJoint.mjJNT_SLIDE else arm_rot
        if limits is not None and j > 0:
            n_limited += _apply_limits(js, jm, j, limits)
        for part in geo.of_body(j):
            gname = _geom_name(jm, part)
            if part.hull is not None:
                mname = f"hull:{gname}"
                v = np.asarray(part.hull.vertices, dtype=np.float64)
                f = np.asarray(part.hull.faces, dtype=np.int64)
                spec.add_mesh(
                    name=mname, uservert=v.ravel().tolist(), userface=f.ravel().tolist()
                ).info = src
                meshes[mname] = (v, f)
                g = b.add_geom(name=gname, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mname)
            elif part.geom_type == "sphere":
                g = b.add_geom(
                    name=gname,
                    type=mujoco.mjtGeom.mjGEOM_SPHERE,
                    pos=part.start,
                    size=[part.radius, 0, 0],
                )
            else:
                g = b.add_geom(
                    name=gname,
                    type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                    fromto=[*part.start, *part.end],
                    size=[part.radius, 0, 0],
                )
            g.density = geom_density[id(part)]
            g.rgba = _TIP_RGBA if part.kind == "tip" else _BONE_RGBA
            g.info = src
            geoms_info.append(
                {
                    "name": gname,
                    "body": body_names[j],
                    "type": part.geom_type,
                    "radius_m": part.radius,
                    "radius_source": part.radius_source,
                    "axis": part.axis,
                }
            )
        if not geo.of_body(j):
            m_ph, i_ph = placeholder_inertia(s, density)
            b.explicitinertial = True
            b.mass = m_ph
            b.inertia = i_ph
            b.ipos = [0.0, 0.0, 0.0]
        bodies.append(b)
        joints_of.append(js)

    for site in sk.end_sites:
        st = bodies[site.parent].add_site(
            name=site.name,
            pos=site.offset,
            size=[0.01 * s, 0, 0],
            rgba=_END_SITE_RGBA,
            group=_END_SITE_GROUP,
        )
        st.info = sk.names[site.parent]
    for c in contacts:
        st = bodies[c.index].add_site(
            name=f"{CONTACT_SITE_PREFIX}{body_names[c.index]}",
            pos=c.point,
            size=[0.02 * s, 0, 0],
            rgba=_CONTACT_SITE_RGBA,
            group=_CONTACT_SITE_GROUP,
        )
        st.info = sk.names[c.index]

    # A camera that keeps a fixed world offset from the character's centre of mass.
    cam_pos, cam_R = _camera_pose(all_pts + np.array([0.0, 0.0, lift]), max(sk.extent, sk.height))
    R_root = R0[0]
    root_world = root_pos
    cam = bodies[0].add_camera(
        name="track",
        mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM,
        pos=R_root.T @ (cam_pos - root_world),
        quat=matrix_to_quat(R_root.T @ cam_R),
        fovy=45.0,
    )
    cam.info = sk.names[0]

    model = _compile(spec, "bodies and geometry")
    jm.check_model(model)

    # ------------------------------------------------------------ collision filtering
    excluded = rest_overlaps(model, s)
    for pair in excluded:
        ex = spec.add_exclude(bodyname1=pair.body1, bodyname2=pair.body2)
        ex.name = f"rest:{pair.body1}|{pair.body2}"
        ex.info = jm.joint_name(pair.body1)
    if excluded:
        model = _compile(spec, "collision filtering")
    ref_excluded: list[ExcludedPair] = []
    if options.exclude_reference_overlaps and motions:
        ref_excluded = reference_overlaps(model, [(m.name, jm.to_qpos(m)) for m in motions])
        for pair in ref_excluded:
            ex = spec.add_exclude(bodyname1=pair.body1, bodyname2=pair.body2)
            ex.name = f"reference:{pair.body1}|{pair.body2}"
            ex.info = jm.joint_name(pair.body1)
        if ref_excluded:
            model = _compile(spec, "collision filtering (reference motions)")
    left = self_contacts(model)
    if left:
        b1, b2, d = left[0]
        raise ModelBuildError(
            f"rest pose still has {len(left)} self-contacts after filtering "
            f"({model.body(b1).name}–{model.body(b2).name}, distance {d:.3g} m)",
            joint=jm.joint_name(model.body(b1).name),
        )

    # ------------------------------------------------------------ actuators
    n_act = 0
    if options.actuators:
        n_act = len(add_actuators(spec, servos(model, jm, s)))
        model = _compile(spec, "actuators")

    # ------------------------------------------------------------ report
    ids = jm.body_ids(model)
    body_mass = {body_names[j]: float(model.body_mass[ids[j]]) for j in range(J)}
    info: dict[str, Any] = {
        "name": spec.modelname,
        "joint_type": options.joint_type,
        "geometry": options.geometry,
        "scale_m": float(s),
        "num_bodies": J,
        "num_geoms": len(geo.parts),
        "num_joints": int(model.njnt),
        "nq": int(model.nq),
        "nv": int(model.nv),
        "total_mass_kg": float(sum(body_mass.values())),
        "body_mass_kg": body_mass,
        "density_kg_m3": float(density),
        "mass_scale": float(mass_scale),
        "volume_m3": float(shares.sum()),
        "geom_volume_sum_m3": float(volumes.sum()),
        "massless_bodies": [body_names[j] for j in massless],
        "radii_source": geo.radii_source,
        "geoms": geoms_info,
        "skipped_bones": [
            {"body": body_names[b], "target": t, "reason": r} for b, t, r in geo.skipped
        ],
        "contact_bodies": [c.to_dict() for c in contacts],
        "excluded_pairs": {
            "parent_child": J - 1,
            "rest_overlap": len(excluded),
            "reference_overlap": len(ref_excluded),
            "pairs": [p.to_dict() for p in (*excluded, *ref_excluded)],
        },
        "skin_floor": {
            "applied": bool(asset is not None and options.skin_floor),
            "tolerance_m": options.skin_floor_tolerance * s,
            "changed_parts": len(skin_fixes),
            "fixes": [f.to_dict(body_names) for f in skin_fixes],
        },
        "limits": {"source": limits_source, "limited_joints": n_limited},
        "slide_joints": [sk.names[j] for j in range(J) if slides[j]],
        "max_translation_deviation_m": {
            sk.names[j]: float(deviation[j]) for j in range(1, J) if deviation[j] > 0
        },
        "renamed": {sk.names[j]: body_names[j] for j in range(J) if body_names[j] != sk.names[j]},
        "actuators": n_act,
        "rest_lift_m": lift,
        "options": options.to_dict(),
    }
    return Built(
        spec=spec,
        model=model,
        joint_map=jm,
        info=info,
        contact_bodies=tuple(contacts),
        excluded_pairs=(*excluded, *ref_excluded),
        meshes=meshes,
    )
