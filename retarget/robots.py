"""Loading robot MJCFs the way retargeting and simulation need them."""

from __future__ import annotations

import os
from pathlib import Path

import mujoco

from act_phys.errors import FormatError

__all__ = ["load_robot"]


def load_robot(path: str | os.PathLike[str], *, floor: bool = True) -> mujoco.MjModel:
    """Compile a robot MJCF through ``MjSpec``.

    Robot descriptions usually come without ground; with ``floor=True`` (the default)
    a collidable plane at z = 0 is added when the model has none, so that a
    simulation stands on something (:func:`retarget.simulate` itself simulates the
    model as given, floor or not). Raises :class:`FormatError` naming the file when
    it is missing or MuJoCo refuses it.
    """
    from retarget.simulate import add_floor, has_floor

    p = Path(path)
    if not p.is_file():
        raise FormatError("no such file", path=p)
    try:
        spec = mujoco.MjSpec.from_file(str(p))
        model = spec.compile()
        if floor and not has_floor(model):
            add_floor(spec)
            model = spec.compile()
    except ValueError as exc:
        raise FormatError(f"MuJoCo cannot load the model: {exc}", path=p) from None
    return model
