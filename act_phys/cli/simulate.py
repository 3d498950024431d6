"""``act-phys simulate PATH``: does the motion survive physics?

Tracks the motion in MuJoCo with PD control plus inverse-dynamics feed-forward, the
root unactuated (:func:`retarget.simulate`), prints a summary and writes the rollout.

Inputs
    ``PATH`` is one of

    - a robot motion ``.npz`` (the output of ``act-phys retarget``: ``fps``,
      ``root_pos`` (T, 3) m, ``root_quat`` (T, 4) wxyz (or as ``quat_order`` says),
      ``dof_pos`` (T, D) and ``joint_names`` (D,) of hinge/slide joints in any order;
      :class:`retarget.robot_motion.RobotMotion` files) with ``--robot ROBOT.xml``;
    - a plain ``.npz`` with a ``qpos`` array (T, nq) (and ``fps``, else ``--fps``) on
      ``--robot`` or ``--model``;
    - a motion file (BVH, glTF/GLB clip, AnyTop features, act-phys NPZ motion), put on
      ``--model DIR`` (a folder from ``act-phys build``: ``model.xml`` + ``joint_map.json``)
      or on a model built with the mjcf defaults (a glTF asset from its skinned mesh with
      limits inferred from all its clips; other files with free joints).

    A robot MJCF without a floor gets a plane at z = 0 (a skeleton built by mjcf has one).
    ``--frames A:B`` simulates a slice (many BVH files start with a T-pose frame).

Output
    ``-o OUT.npz`` the rollout (:meth:`retarget.Rollout.save`); ``--json OUT.json`` its
    report (summary, per-channel effort against budget, per-frame errors, the checks'
    report on the simulated motion). Exit 0 whatever the outcome (2 on bad input).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from act_phys.cli._inputs import load_model
from act_phys.errors import FormatError, InputError

__all__ = ["load_reference", "read_robot_motion", "register", "run"]

_ROBOT_KEYS = ("root_pos", "root_quat", "dof_pos", "joint_names")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "simulate",
        help="track a motion in MuJoCo (PD + inverse dynamics): falls, tracking error, torques",
        description="Track a skeleton or robot motion in MuJoCo with PD control and "
        "inverse-dynamics feed-forward (root unactuated), report whether and when it "
        "falls, the tracking error, torques against their budget, contact forces and "
        "the physical checks of the simulated motion.",
    )
    p.add_argument("path", type=Path, help="motion file, robot motion .npz or qpos .npz")
    p.add_argument("--clip", help="glTF animation name (default: the first)")
    p.add_argument("--robot", type=Path, metavar="ROBOT.xml", help="robot MJCF of a robot motion")
    p.add_argument("--model", type=Path, metavar="DIR", help="model folder from 'act-phys build'")
    p.add_argument("--frames", metavar="A:B", help="simulate frames A to B (Python slice)")
    p.add_argument("--fps", type=float, help="frame rate of a qpos .npz without 'fps'")
    p.add_argument(
        "--residual-force",
        type=float,
        default=0.0,
        metavar="B",
        help="residual root wrench budget, fraction of body weight (default 0: none)",
    )
    p.add_argument(
        "--control", default="auto", choices=("auto", "pd", "actuators"), help="default: auto"
    )
    p.add_argument("--timestep", type=float, help="simulation timestep in s (default: model's)")
    p.add_argument(
        "--no-feedforward", action="store_true", help="PD only, no inverse-dynamics torques"
    )
    p.add_argument("--no-check", action="store_true", help="skip the checks on the rollout")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="OUT.npz")
    p.add_argument("--json", type=Path, metavar="OUT.json", help="write the report as JSON")
    p.set_defaults(func=run)


def _frames(text: str | None, T: int) -> slice:
    if text is None:
        return slice(None)
    parts = text.split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        a = int(parts[0]) if parts[0].strip() else None
        b = int(parts[1]) if parts[1].strip() else None
    except ValueError:
        raise InputError(f"--frames must be A:B (e.g. 1:600), got {text!r}") from None
    sl = slice(a, b)
    if len(range(T)[sl]) == 0:
        raise InputError(f"--frames {text} selects no frame of {T}")
    return sl


def _load_robot(path: Path) -> Any:
    """The robot MJCF compiled through MjSpec, with a floor added when it has none."""
    from retarget.robots import load_robot

    return load_robot(path)


def read_robot_motion(path: Path, model: Any) -> tuple[np.ndarray, float]:
    """(qpos (T, nq), fps) of a robot motion npz on ``model``.

    The root's free joint takes ``root_pos`` and ``root_quat`` (wxyz); each of
    ``joint_names`` must name a hinge or slide joint of the model (the others keep
    ``qpos0``).
    """
    import mujoco

    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in (*_ROBOT_KEYS, "fps") if k not in z.files]
            if missing:
                raise FormatError(f"robot motion npz lacks {missing}", path=path)
            root_pos = np.asarray(z["root_pos"], dtype=np.float64)
            root_quat = np.asarray(z["root_quat"], dtype=np.float64)
            dof_pos = np.asarray(z["dof_pos"], dtype=np.float64)
            names = [str(n) for n in np.asarray(z["joint_names"]).ravel()]
            fps = float(np.asarray(z["fps"]).ravel()[0])
            order = str(z["quat_order"]) if "quat_order" in z.files else "wxyz"
    except (OSError, ValueError) as exc:
        raise FormatError(f"cannot read npz: {exc}", path=path) from None
    if order not in ("wxyz", "xyzw"):
        raise FormatError(f"quat_order must be 'wxyz' or 'xyzw', got {order!r}", path=path)
    if order == "xyzw":
        from act_phys.rotations import xyzw_to_quat

        root_quat = xyzw_to_quat(root_quat)
    T = len(root_pos)
    if root_pos.shape != (T, 3) or root_quat.shape != (T, 4) or dof_pos.shape != (T, len(names)):
        raise FormatError(
            f"shapes root_pos {root_pos.shape}, root_quat {root_quat.shape}, dof_pos "
            f"{dof_pos.shape} do not fit {len(names)} joint names over {T} frames",
            path=path,
        )
    free = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    if not free:
        raise InputError("the robot has no free joint to take root_pos / root_quat")
    q = np.repeat(np.asarray(model.qpos0, dtype=np.float64)[None], T, axis=0)
    adr = int(model.jnt_qposadr[free[0]])
    q[:, adr : adr + 3] = root_pos
    q[:, adr + 3 : adr + 7] = root_quat
    valid = [
        model.joint(j).name
        for j in range(model.njnt)
        if int(model.jnt_type[j])
        in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    ]
    for i, name in enumerate(names):
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if j < 0 or name not in valid:
            raise InputError(
                f"{path}: joint {name!r} is not a hinge or slide of the robot; its joints: {valid}"
            )
        q[:, int(model.jnt_qposadr[j])] = dof_pos[:, i]
    return q, fps


def _npz_keys(path: Path) -> set[str]:
    try:
        with np.load(path, allow_pickle=False) as z:
            return set(z.files)
    except (OSError, ValueError):
        return set()


def load_reference(args: argparse.Namespace) -> dict[str, Any]:
    """Resolve the command's inputs: ``model``, ``qpos``, ``fps`` and a ``source`` dict."""
    from act_phys.io import detect_format, load, load_asset

    path: Path = args.path
    if not path.is_file():
        raise FormatError("no such file", path=path)
    if args.robot is not None and args.model is not None:
        raise InputError("give either --robot or --model, not both")
    source: dict[str, Any] = {"path": str(path)}
    keys = _npz_keys(path) if path.suffix.lower() == ".npz" else set()
    if set(_ROBOT_KEYS) <= keys:
        if args.robot is None:
            raise InputError(f"{path} is a robot motion: give the robot MJCF (--robot)")
        model = _load_robot(args.robot)
        qpos, fps = read_robot_motion(path, model)
        source["robot"] = str(args.robot)
    elif "qpos" in keys:
        if args.robot is not None:
            model = _load_robot(args.robot)
            source["robot"] = str(args.robot)
        elif args.model is not None:
            model, _ = load_model(args.model)
            source["model"] = str(args.model)
        else:
            raise InputError(f"{path} holds a qpos array: give its model (--robot or --model)")
        with np.load(path, allow_pickle=False) as z:
            qpos = np.asarray(z["qpos"], dtype=np.float64)
            fps = float(np.asarray(z["fps"]).ravel()[0]) if "fps" in z.files else args.fps
        if args.fps is not None:
            fps = args.fps
        if fps is None:
            raise InputError(f"{path} has no 'fps' array: give --fps")
    else:
        if args.robot is not None:
            raise InputError(
                f"{path} is a skeleton motion; retarget it onto the robot first "
                "('act-phys retarget') and simulate the robot motion"
            )
        asset = None
        if detect_format(path) == "gltf":
            asset = load_asset(path)
            motion = asset.clip(args.clip)
        else:
            motion = load(path, clip=args.clip)
        source["clip"] = motion.name
        fps = motion.fps
        if args.model is not None:
            model, jm = load_model(args.model)
            if jm is None:
                raise InputError(f"{args.model} has no joint_map.json to put the motion on")
            source["model"] = str(args.model)
        else:
            from mjcf import build_for_motion

            built = build_for_motion(motion, asset)
            model, jm = built.model, built.joint_map
            source["model"] = "built with mjcf defaults"
        qpos = jm.to_qpos(motion)
    sl = _frames(args.frames, len(qpos))
    if args.frames is not None:
        source["frames"] = args.frames
    return {"model": model, "qpos": np.asarray(qpos)[sl], "fps": float(fps), "source": source}


def run(args: argparse.Namespace) -> int:
    from retarget.simulate import SimulateOptions, simulate

    options = SimulateOptions(
        control=args.control,
        feedforward=not args.no_feedforward,
        timestep=args.timestep,
        residual_force=args.residual_force,
        check=not args.no_check,
        progress=True,
    )
    ref = load_reference(args)
    rollout = simulate(ref["model"], ref["qpos"], ref["fps"], options)
    print(rollout.table())
    rollout.save(args.output)
    print(f"wrote {args.output}")
    if args.json is not None:
        rollout.to_json(args.json, source=ref["source"])
        print(f"wrote {args.json}")
    return 0
