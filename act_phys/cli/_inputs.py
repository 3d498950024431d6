"""What the commands that take "a motion, maybe a model" share.

``check``, ``corrupt``, ``refine`` and ``simulate`` accept a motion file (BVH, glTF
clip, NPZ) or a plain ``.npz`` holding a ``qpos`` array, and optionally ``--model``: a
folder written by ``act-phys build`` or an MJCF file. Without ``--model`` the body is
built by :func:`mjcf.build_for_motion` (one rule for all commands).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from act_phys.errors import FormatError, InputError

__all__ = ["load_model", "motion_inputs", "read_qpos_npz"]


def read_qpos_npz(path: Path) -> tuple[np.ndarray, float | None] | None:
    """(qpos, fps or None) from a plain ``.npz`` with a ``qpos`` array, else None."""
    if path.suffix.lower() != ".npz":
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            if "qpos" not in z.files:
                return None
            q = np.asarray(z["qpos"], dtype=np.float64)
            fps = float(z["fps"]) if "fps" in z.files else None
    except (OSError, ValueError) as exc:
        raise FormatError(f"cannot read npz: {exc}", path=path) from None
    return q, fps


def load_model(path: Path) -> tuple[Any, Any]:
    """(MjModel, JointMap or None) from a build folder or an MJCF file; FormatError
    naming the file when it is missing or MuJoCo refuses it."""
    import mujoco

    xml = path / "model.xml" if path.is_dir() else path
    if not xml.is_file():
        raise FormatError(
            "no model.xml in the model folder" if path.is_dir() else "no such file", path=xml
        )
    try:
        model = mujoco.MjSpec.from_file(str(xml)).compile()
    except ValueError as exc:
        raise FormatError(f"MuJoCo cannot load the model: {exc}", path=xml) from None
    jm = None
    jm_path = xml.parent / "joint_map.json"
    if jm_path.is_file():
        from mjcf.joint_map import JointMap

        jm = JointMap.load(jm_path)
    return model, jm


def motion_inputs(
    path: Path, *, clip: str | None, model_path: Path | None, fps: float | None = None
) -> dict[str, Any]:
    """Resolve a command's inputs.

    Returns ``model``, ``qpos`` (T, nq), ``fps``, ``joint_map`` (None for an MJCF
    without one), ``motion`` and ``asset`` (None for a qpos input / a non-glTF file).
    """
    from act_phys.io import detect_format, load, load_asset

    if not path.is_file():
        raise FormatError("no such file", path=path)
    qp = read_qpos_npz(path)
    if qp is not None:
        if model_path is None:
            raise InputError(f"{path} holds a qpos array: give the model it runs on (--model)")
        model, jm = load_model(model_path)
        qpos, npz_fps = qp
        rate = fps if fps is not None else npz_fps
        if rate is None:
            raise InputError(f"{path} has no 'fps' array: give --fps")
        return {
            "model": model,
            "qpos": qpos,
            "fps": rate,
            "joint_map": jm,
            "motion": None,
            "asset": None,
        }
    asset = None
    if detect_format(path) == "gltf":
        asset = load_asset(path)
        motion = asset.clip(clip)
    else:
        motion = load(path, clip=clip)
    if model_path is not None:
        model, jm = load_model(model_path)
        if jm is None:
            raise InputError(
                f"{model_path} has no joint_map.json, so a motion file cannot be put on it; "
                "pass a qpos .npz instead"
            )
    else:
        from mjcf import build_for_motion

        built = build_for_motion(motion, asset)
        model, jm = built.model, built.joint_map
    return {
        "model": model,
        "qpos": jm.to_qpos(motion),
        "fps": motion.fps,
        "joint_map": jm,
        "motion": motion,
        "asset": asset,
    }
