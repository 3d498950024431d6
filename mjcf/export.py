"""Write a built model to a folder, atomically: all of it, or nothing.

Layout::

    DIR/model.xml         MJCF from MjSpec.to_xml (loads with MjModel.from_xml_path)
    DIR/assets/*.stl      one file per convex-hull mesh (only with hull geometry)
    DIR/joint_map.json    the JointMap (skeleton included), see mjcf.joint_map
    DIR/build_info.json   the build report (Built.info)

The folder is assembled in a temporary sibling, the XML is loaded back with MuJoCo and
compared with the built model, and only then renamed onto ``DIR``.

MuJoCo's XML writer prints numbers with 6 significant digits, so the model loaded from
``model.xml`` matches ``Built.model`` to about 1e-6 relative (body positions, masses),
not bit for bit; ``joint_map.json`` keeps the skeleton exactly.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import mujoco
import numpy as np
import trimesh

from act_phys._atomic import atomic_dir
from act_phys.errors import FormatError, ModelBuildError
from mjcf.builder import Built
from mjcf.joint_map import JointMap

__all__ = ["JOINT_MAP_JSON", "MODEL_XML", "load_model_folder", "write_model_folder"]

MODEL_XML = "model.xml"
JOINT_MAP_JSON = "joint_map.json"
BUILD_INFO_JSON = "build_info.json"
ASSETS = "assets"
#: Relative agreement required between the reloaded XML and the built model.
RELOAD_RTOL = 1e-4


def _file_name(i: int, mesh: str) -> str:
    slug = re.sub(r"[^A-Za-z0-9_.-]+", "_", mesh).strip("_") or "mesh"
    return f"{i:03d}_{slug[:60]}.stl"


def _check_reload(built: Built, model: mujoco.MjModel) -> None:
    ref = built.model
    for attr in ("nq", "nv", "nbody", "ngeom", "njnt", "nsite", "nu"):
        if getattr(ref, attr) != getattr(model, attr):
            raise ModelBuildError(
                f"model.xml reloads with {attr}={getattr(model, attr)}, built model has "
                f"{getattr(ref, attr)}"
            )
    scale = float(built.info.get("scale_m", 1.0))
    if not np.allclose(model.body_mass, ref.body_mass, rtol=RELOAD_RTOL, atol=1e-12):
        raise ModelBuildError("model.xml reloads with different body masses")
    if not np.allclose(model.body_pos, ref.body_pos, rtol=0, atol=RELOAD_RTOL * scale):
        raise ModelBuildError("model.xml reloads with different body positions")


def write_model_folder(built: Built, path: str | os.PathLike[str]) -> Path:
    """Write ``built`` into folder ``path`` (replacing it only once everything is
    written and the XML reloaded); returns the folder."""
    target = Path(path)
    with atomic_dir(target) as tmp:
        spec = built.spec.copy()
        if built.meshes:
            (tmp / ASSETS).mkdir()
            files = {}
            for i, (name, (v, f)) in enumerate(sorted(built.meshes.items())):
                fname = _file_name(i, name)
                trimesh.Trimesh(vertices=v, faces=f, process=False).export(tmp / ASSETS / fname)
                files[name] = fname
            for mesh in spec.meshes:
                if mesh.name in files:
                    mesh.file = files[mesh.name]
                    mesh.uservert = []
                    mesh.userface = []
            spec.meshdir = ASSETS
            spec.modelfiledir = str(tmp)
        try:
            xml = spec.to_xml()
        except ValueError as exc:
            raise ModelBuildError(f"MuJoCo could not write the model: {exc}") from exc
        (tmp / MODEL_XML).write_text(xml, encoding="utf-8")
        built.joint_map.save(tmp / JOINT_MAP_JSON)
        (tmp / BUILD_INFO_JSON).write_text(
            json.dumps(built.info, indent=1, allow_nan=True, default=str), encoding="utf-8"
        )
        try:
            reloaded = mujoco.MjModel.from_xml_path(str(tmp / MODEL_XML))
        except ValueError as exc:
            raise ModelBuildError(f"the written model.xml does not load: {exc}") from exc
        _check_reload(built, reloaded)
    return target


def load_model_folder(path: str | os.PathLike[str]) -> tuple[mujoco.MjModel, JointMap]:
    """The model and joint map of a folder written by :func:`write_model_folder`."""
    p = Path(path)
    xml = p / MODEL_XML
    if not xml.is_file():
        raise FormatError(f"no {MODEL_XML} in the model folder", path=p)
    try:
        model = mujoco.MjModel.from_xml_path(str(xml))
    except ValueError as exc:
        raise FormatError(f"MuJoCo cannot load it: {exc}", path=xml) from None
    jm = JointMap.load(p / JOINT_MAP_JSON)
    jm.check_model(model)
    return model, jm
