"""mjcf: any skeleton (and its skinned mesh) → a MuJoCo articulated body.

``build(skeleton, asset=None, motions=(), options=BuildOptions()) -> Built`` makes the
model through ``mujoco.MjSpec``; ``Built.joint_map`` converts motions to qpos and back;
``write_model_folder`` (or ``Built.save``) writes ``model.xml``, mesh assets and
``joint_map.json``; ``load_model_folder`` reads them back.
"""

from mjcf.builder import Built, build
from mjcf.export import load_model_folder, write_model_folder
from mjcf.for_motion import build_for_motion
from mjcf.joint_map import JointMap
from mjcf.options import BuildOptions

__all__ = [
    "BuildOptions",
    "Built",
    "JointMap",
    "build",
    "build_for_motion",
    "load_model_folder",
    "write_model_folder",
]
